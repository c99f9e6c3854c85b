"""`eventsim info`: the short summary and the JSON for scripts."""

import json
import shutil

from click.testing import CliRunner

from eventsim.cli import main
from eventsim.tools.info import dataset_info, format_info
from test_tools_common import H, W, make_dataset, run_cli, write_sequence


def test_info_json_and_summary(tmp_path):
    root = tmp_path / "DATA"
    events = make_dataset(root)
    result = CliRunner().invoke(main, ["info", "--json", str(root)])
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)
    assert set(info["splits"]) == {"train", "val", "test"}
    assert info["splits"]["train"]["sequences"] == 2 and info["splits"]["train"]["towns"] == {"1": 2}
    seq = {s["key"]: s for s in info["sequences"]}
    s = seq["town01/seq_0000"]
    assert (s["frames"], s["labels"], s["vehicle_states"], s["duration_s"]) == (100, 5, 200, 0.2)
    assert s["events"] == len(events["town01/seq_0000"]["t"]) and abs(s["event_rate_hz"] - s["events"] / 0.2) < 1e-6
    assert s["contrast_threshold_pos"] == 0.2 and s["resolution"] == f"{W}x{H}"
    assert 2.0 <= s["depth_min_m"] < s["depth_max_m"] <= 80.0 and abs(s["far_fraction"] - 3 / H) < 1e-6
    assert abs(sum(s["class_histogram"].values()) - 1) < 1e-4 and s["class_histogram"]["sky"] == round(3 / H, 6)
    summary = CliRunner().invoke(main, ["info", str(root)])
    assert summary.exit_code == 0
    assert "train  2 sequences (town01: 2)" in summary.output and "town05/seq_0001 [test]" in summary.output


def test_a_town_the_world_does_not_know_has_no_split(tmp_path):
    root = tmp_path / "DATA"
    write_sequence(root, 1, 0)
    shutil.copytree(root / "town01/seq_0000", root / "town04/seq_0000")  # unlisted, and scenes has no town 4
    info = dataset_info(root)
    assert {s["key"]: s["split"] for s in info["sequences"]} == {"town01/seq_0000": "train", "town04/seq_0000": None}
    assert "None   1 sequences (town04: 1)" in format_info(info)


def test_info_exits_1_when_a_sequence_is_unreadable_and_still_prints_the_rest(tmp_path):
    root = tmp_path / "DATA"
    make_dataset(root)
    shutil.rmtree(root / "town05/seq_0000/render.zarr/t_us")
    code, out = run_cli("info", root)
    assert code == 1, out
    assert "town01/seq_0000 [train]" in out and "town05/seq_0000: unreadable:" in out and "array 't_us' is missing" in out
    assert f"1 sequence(s) of {root} cannot be read; `eventsim validate {root}` lists every problem" in out
    code, out = run_cli("info", "--json", root)
    assert code == 1 and "town05/seq_0000" in out
