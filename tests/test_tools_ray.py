"""Ray executor: a private Ray head on this machine (``--ray-address local``) runs the same tasks.

Skipped when Ray is not installed (it is the optional extra ``eventsim[ray]``). About 30 s: each
Ray start costs 4-8 s here.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest
from click.testing import CliRunner

from eventsim.cli import main
from eventsim.tools.validate import validate_dataset
from test_tools_common import write_sequence

ray = pytest.importorskip("ray")


def _dataset(root, n=3):
    for index in range(n):
        write_sequence(root, 1, index, events=False)


def _files(root):
    manifest = json.loads((root / "dataset.json").read_text())
    return {k: v["files"] for k, v in manifest["sequences"].items()}


def die_once(progress, marker, value):
    """Kills its worker process the first time it runs (a crashed node); returns value on the retry."""
    if not os.path.exists(marker):
        open(marker, "w").close()
        os._exit(1)
    progress(1)
    return value


def test_ray_convert_is_byte_identical_and_retries(tmp_path, monkeypatch):
    local, cluster = tmp_path / "local", tmp_path / "cluster"
    _dataset(local)
    shutil.copytree(local, cluster)
    assert CliRunner().invoke(main, ["convert", str(local)]).exit_code == 0
    result = CliRunner().invoke(main, ["convert", str(cluster), "--ray-address", "local"])
    assert result.exit_code == 0, result.output
    assert _files(cluster) == _files(local)  # same sizes and sha256 of every render.zarr and events.h5
    assert validate_dataset(cluster) == []

    from eventsim.parallel import run_tasks

    # the private head's workers inherit this environment: let them import this test module
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([os.path.dirname(__file__), os.environ.get("PYTHONPATH", "")]))
    tasks = [{"marker": str(tmp_path / f"died{i}"), "value": i} for i in range(2)]
    out = run_tasks(die_once, tasks, workers=1, total_units=2, desc="retry", ray_address="local", max_retries=2)
    assert sorted(r for _, r in out) == [0, 1]
    assert all((tmp_path / f"died{i}").exists() for i in range(2))  # each task died once and was retried


def test_killed_ray_run_resumes(tmp_path):
    local, cluster = tmp_path / "local", tmp_path / "cluster"
    _dataset(local, n=4)
    shutil.copytree(local, cluster)
    assert CliRunner().invoke(main, ["convert", str(local)]).exit_code == 0
    cmd = [sys.executable, "-m", "eventsim.cli", "convert", str(cluster), "--ray-address", "local"]
    # own session: the driver and the Ray processes it starts are killed together, by group id
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not list(cluster.glob("town01/seq_*/events.h5")):
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    result = CliRunner().invoke(main, ["convert", str(cluster), "--ray-address", "local"])
    assert result.exit_code == 0, result.output
    assert _files(cluster) == _files(local)
    assert validate_dataset(cluster) == []
