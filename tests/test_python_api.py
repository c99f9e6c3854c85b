"""The README's "Python API" section runs as written, in a fresh interpreter, and does what it says.

The block runs without ``MUJOCO_GL`` in its environment: ``render_dataset`` must choose the GL
platform itself, as it does for a user's script. Then the stage functions' rules: a second call
skips what is finished, and the commands write the same bytes as the functions.
"""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

from click.testing import CliRunner

from conftest import needs_gl
from eventsim.cli import main
from eventsim.convert import ConvertConfig, convert_dataset
from eventsim.formats.manifest import MANIFEST_NAME, sequence_key
from eventsim.render import RenderConfig, render_dataset

README = Path(__file__).resolve().parents[1] / "README.md"
SMALL = RenderConfig(seconds=0.2, lead_in_s=0.2, width=64, height=32)


def python_api_block() -> str:
    """The one ``python`` code block of the README's "Python API" section."""
    text = README.read_text()
    assert "\n## Python API\n" in text, "README.md has no 'Python API' section"
    section = text.split("\n## Python API\n", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert len(blocks) == 1, f"expected one python block in the Python API section, found {len(blocks)}"
    return blocks[0]


@needs_gl
def test_readme_python_api_runs_as_written(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    result = subprocess.run([sys.executable, "-c", python_api_block()], cwd=tmp_path, env=env, capture_output=True, text=True,
                            timeout=600)
    assert result.returncode == 0, result.stderr
    seq = json.loads((tmp_path / "DATA" / MANIFEST_NAME).read_text())["sequences"][sequence_key(1, 0)]
    assert {"render.zarr", "events.h5"} <= set(seq["files"]) and seq["split"] == "train"
    n_events = seq["convert"]["n_events"]
    assert n_events > 0
    assert result.stdout.split() == [str(n_events), "(32,", "64)", "RAMNet"]


@needs_gl
def test_functions_skip_what_is_finished_and_match_the_commands(tmp_path):
    api, cli = tmp_path / "api", tmp_path / "cli"
    first = render_dataset(SMALL, api, town=5, sequences=1, master_seed=4, progress=False)
    assert first.rendered == (sequence_key(5, 0),) and first.skipped == ()
    again = render_dataset(SMALL, api, town=5, sequences=2, master_seed=4, progress=False)
    assert again.rendered == (sequence_key(5, 1),) and again.skipped == first.rendered
    plan = convert_dataset(api, ConvertConfig(), dry_run=True, progress=False)
    assert plan.converted == again.skipped + again.rendered and plan.master_seed == 4  # the render's seed, from dataset.json
    assert not list(api.glob("town05/seq_*/events.h5"))  # a dry run writes nothing
    done = convert_dataset(api, ConvertConfig(), progress=False)
    assert done.converted == plan.converted and done.frames == 2 * SMALL.n_frames
    assert convert_dataset(api, ConvertConfig(), progress=False).skipped == plan.converted

    args = ["--resolution", "64x32", "--seconds", "0.2", "--lead-in", "0.2", "--seed", "4", "--out", str(cli)]
    assert CliRunner().invoke(main, ["render", "--town", "5", "--sequences", "2", *args]).exit_code == 0
    assert CliRunner().invoke(main, ["convert", str(cli)]).exit_code == 0
    assert (api / MANIFEST_NAME).read_bytes() == (cli / MANIFEST_NAME).read_bytes()  # every file's sha256
