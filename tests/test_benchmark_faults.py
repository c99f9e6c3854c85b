"""`benchmark run` on bad input: one line, a non-zero exit status, and nothing generated or written first.

Run folders and datasets are written by hand here (a few small files), so no test renders or trains.
"""

import json

import pytest
from click.testing import CliRunner

from benchmark.cli import main
from benchmark.data import check_dataset, expected_render_config
from benchmark.errors import DatasetError, RunFolderError
from benchmark.profiles import PROFILES
from benchmark.report import RESULTS_FORMAT
from benchmark.run_folder import check_run_folder
from benchmark.train import TRAIN_FORMAT, fingerprint, model_dir
from eventsim.errors import FormatError
from eventsim.formats.manifest import MANIFEST_FORMAT, save_manifest
from ramnet.checkpoint import save_state
from test_tools_common import flip_a_byte, make_dataset, read_only

SMOKE, QUICK = PROFILES["smoke"], PROFILES["quick"]


def _fails(*args: object, status: int = 1) -> str:
    """``benchmark ARGS``: asserts the exit status and a report without traceback; returns the error line."""
    result = CliRunner().invoke(main, [str(a) for a in args])
    assert result.exit_code == status, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in result.output and "PosixPath" not in result.output, result.output
    errors = [line for line in result.output.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1 and result.output.rstrip().endswith(errors[0]), result.output
    return errors[0]


def _run(tmp_path, *args: object, status: int = 1) -> str:
    """``benchmark run --profile smoke --data tmp/d --out tmp/run ARGS`` (later options win); asserts no data was generated."""
    line = _fails("run", "--profile", "smoke", "--data", tmp_path / "d", "--out", tmp_path / "run", *args, status=status)
    assert not (tmp_path / "d").exists() or not any((tmp_path / "d").glob("town*")), "data generated before the refusal"
    return line


def _train_state(profile, seed: int) -> dict:
    return {"format": TRAIN_FORMAT, "profile": profile.name, "fingerprint": fingerprint(profile.to_dict()), "seed": seed,
            "iteration": 2}


def _done(profile, seed: int) -> dict:
    return {"iterations": profile.iterations, "seed": seed, "fingerprint": fingerprint(profile.to_dict())}


def _results(profile, seed: int) -> dict:
    return {"format": RESULTS_FORMAT, "config": {"profile": json.loads(json.dumps(profile.to_dict())), "seed": seed}}


def _write_run(run, what: str, profile, seed: int) -> str:
    """A run folder holding one file (``what``) of a run with ``profile`` and ``seed`` (a model's in the folder
    of seed 0, the smoke profile's); returns the file's path."""
    folder = model_dir(run, "i", 0)
    folder.mkdir(parents=True)
    if what == "last.pt":
        save_state(folder / "last.pt", _train_state(profile, seed))
        return str(folder / "last.pt")
    if what == "done.json":
        (folder / "done.json").write_text(json.dumps(_done(profile, seed)))
        return str(folder / "done.json")
    (run / "results.json").write_text(json.dumps(_results(profile, seed)))
    return str(run / "results.json")


@pytest.mark.parametrize("what", ["results.json", "last.pt", "done.json"])
def test_run_folder_of_another_profile_is_refused_before_the_data(tmp_path, what):
    path = _write_run(tmp_path / "run", what, QUICK, 0)
    line = _run(tmp_path)
    assert line == (f"Error: {path}: from a run with profile quick (this run: --profile smoke); "
                    f"choose another --out, or delete {tmp_path / 'run'} to start over")


@pytest.mark.parametrize("what", ["last.pt", "done.json"])
def test_file_of_another_seed_in_a_seeds_folder_is_refused(tmp_path, what):
    path = _write_run(tmp_path / "run", what, SMOKE, 3)  # seed 3's file moved into seed 0's folder
    assert _run(tmp_path).startswith(f"Error: {path}: from a run with seed 3 (this folder: seed 0); choose another --out")


def test_a_run_with_more_seeds_continues_the_folder(tmp_path):
    """Seeds are not settings of the run: results.json of seeds (0,) and seed 1's folder serve a run of (0, 1)."""
    two = SMOKE.with_overrides(seeds=(0, 1))
    _write_run(tmp_path / "run", "results.json", SMOKE, 0)
    folder = model_dir(tmp_path / "run", "i", 1)
    folder.mkdir(parents=True)
    save_state(folder / "last.pt", _train_state(two, 1))
    check_run_folder(tmp_path / "run", two)
    save_state(folder / "last.pt", _train_state(QUICK, 1))  # seed 1's folder is read when seed 1 is trained
    check_run_folder(tmp_path / "run", SMOKE)
    with pytest.raises(RunFolderError, match="seed_1/last.pt: from a run with profile quick"):
        check_run_folder(tmp_path / "run", two)


def test_a_run_folder_of_the_previous_results_format_continues(tmp_path):
    """benchmark-results/2 (before the conditions) has the same layout: its run is continued, its report written anew."""
    path = tmp_path / "run" / "results.json"
    _write_run(tmp_path / "run", "results.json", SMOKE, 0)
    path.write_text(json.dumps({**json.loads(path.read_text()), "format": "benchmark-results/2"}))
    check_run_folder(tmp_path / "run", SMOKE)
    path.write_text(json.dumps({**json.loads(path.read_text()), "format": "benchmark-results/1"}))  # the one-seed layout's
    with pytest.raises(RunFolderError, match="not written by `benchmark run`"):
        check_run_folder(tmp_path / "run", SMOKE)


def test_run_folder_of_the_one_seed_layout_is_refused(tmp_path):
    folder = tmp_path / "run" / "models" / "i"
    folder.mkdir(parents=True)
    save_state(folder / "last.pt", _train_state(SMOKE, 0))
    assert _run(tmp_path) == (f"Error: {folder / 'last.pt'}: from an older `benchmark run` (one seed per model; now "
                              f"models/i/seed_<seed>/); choose another --out, or delete {tmp_path / 'run'} to start over")


def test_debug_shows_the_traceback(tmp_path):
    _write_run(tmp_path / "run", "last.pt", QUICK, 0)
    result = CliRunner().invoke(main, ["--debug", "run", "--profile", "smoke", "--data", str(tmp_path / "d"), "--out", str(tmp_path / "run")])
    assert result.exit_code == 1 and type(result.exception).__name__ == "RunFolderError"


@pytest.mark.parametrize("name, content, words", [
    ("last.pt", b"", "not a readable checkpoint (EOFError"),
    ("last.pt", b"PK\x03\x04 half a zip", "not a readable checkpoint"),
    ("done.json", b'{"iterations": ', "not a training summary"),
    ("best.pt", b"not torch", "not a readable checkpoint"),
])
def test_damaged_file_in_the_run_folder_is_one_line(tmp_path, name, content, words):
    folder = model_dir(tmp_path / "run", "i", 0)
    folder.mkdir(parents=True)
    if name == "best.pt":  # read only for a finished model: evaluation loads it
        (folder / "done.json").write_text(json.dumps(_done(SMOKE, 0)))
    (folder / name).write_bytes(content)
    line = _run(tmp_path)
    assert line.startswith(f"Error: {folder / name}: {words}") and line.endswith(f"delete {folder} to train i (seed_0) again, or choose another --out")


def test_checkpoint_of_another_kind_is_refused(tmp_path):
    folder = model_dir(tmp_path / "run", "i", 0)
    folder.mkdir(parents=True)
    save_state(folder / "last.pt", {"format": "ramnet-checkpoint/1"})  # a best.pt copied over last.pt
    assert "last.pt: not a training state of `benchmark run` (format 'ramnet-checkpoint/1'" in _run(tmp_path)


def test_foreign_results_json_is_not_replaced(tmp_path):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "results.json").write_text('{"accuracy": 0.9}')
    assert "results.json: not written by `benchmark run`" in _run(tmp_path)
    assert (tmp_path / "run" / "results.json").read_text() == '{"accuracy": 0.9}'


def test_out_below_a_file_is_refused(tmp_path):
    (tmp_path / "file").write_text("x")
    line = _fails("run", "--profile", "smoke", "--data", tmp_path / "d", "--out", tmp_path / "file" / "run")
    assert line == f"Error: --out {tmp_path / 'file' / 'run'}: cannot write there (Not a directory); choose another --out"


def test_read_only_out_is_refused_and_nothing_is_created(tmp_path):
    (tmp_path / "ro").mkdir()
    with read_only(tmp_path / "ro"):
        for out in (tmp_path / "ro", tmp_path / "ro" / "new" / "run"):
            line = _fails("run", "--profile", "smoke", "--data", tmp_path / "d", "--out", out)
            assert line.startswith(f"Error: --out {out}: cannot write there (") and line.endswith("choose another --out")
    assert not (tmp_path / "d").exists()


def test_missing_out_is_not_left_behind_by_a_refused_run(tmp_path):
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "notes.txt").write_text("mine")
    line = _fails("run", "--profile", "smoke", "--data", tmp_path / "d", "--out", tmp_path / "a" / "run")
    assert "not a dataset" in line and not (tmp_path / "a").exists()


def test_data_folder_that_is_not_a_dataset_is_left_alone(tmp_path):
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "notes.txt").write_text("mine")
    assert _run(tmp_path) == (f"Error: --data {tmp_path / 'd'}: not a dataset (no dataset.json) and not empty (notes.txt); pass a "
                              "dataset folder, or a new or empty folder to generate the profile's dataset in")
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == ["notes.txt"]


def _manifest(root, render_config: dict, *, complete: bool) -> None:
    """A dataset.json of sequences whose files are recorded but not written: enough for the checks before any read."""
    entry = {"files": {name: {"size": 1, "sha256": "0" * 64} for name in ("render.zarr", "events.h5")}}
    splits = {"town01/seq_0000": "train", "town05/seq_0000": "val", "town05/seq_0001": "test"}
    sequences = {k: {**entry, "split": s} for k, s in splits.items() if complete or s == "train"}
    save_manifest(root, {"format": MANIFEST_FORMAT, "configs": {"render": render_config}, "sequences": sequences})


def test_incomplete_dataset_of_another_profile_says_how_to_complete_it(tmp_path):
    (tmp_path / "d").mkdir()
    _manifest(tmp_path / "d", expected_render_config(QUICK.data), complete=False)
    assert _run(tmp_path) == (f"Error: --data {tmp_path / 'd'}: made for the quick profile and incomplete (no val sequence); "
                              f"complete it with `benchmark run --profile quick --data {tmp_path / 'd'}`, or pass another "
                              "--data for the smoke profile")


def test_dataset_too_small_for_the_profile_is_refused_before_reading_it(tmp_path):
    (tmp_path / "d").mkdir()
    _manifest(tmp_path / "d", expected_render_config(SMOKE.data), complete=True)
    line = _fails("run", "--profile", "quick", "--data", tmp_path / "d", "--out", tmp_path / "run")
    assert line == (f"Error: --data {tmp_path / 'd'} (made for the smoke profile): the 128x64 crop (WxH) is larger than its "
                    "64x32 frames, so the quick profile cannot train on it; pass another --data, or leave it out to generate "
                    "the quick profile's dataset")
    assert not (tmp_path / "run").exists()


def test_dataset_of_short_sequences_is_refused(tmp_path):
    (tmp_path / "d").mkdir()
    _manifest(tmp_path / "d", {**expected_render_config(SMOKE.data), "seconds": 0.4}, complete=True)
    assert "its 0.4 s sequences hold 1 packages of 5 grids, fewer than the 2 of a sample" in _run(tmp_path)


def test_reused_dataset_is_verified_unless_no_verify(tmp_path):
    data = tmp_path / "d"
    make_dataset(data)
    check_dataset(data)  # as written: passes
    flip_a_byte(data / "town05" / "seq_0001" / "events.h5")
    with pytest.raises(FormatError, match=r"town05/seq_0001/events.h5: sha256 differs from its record in dataset.json"):
        check_dataset(data)
    check_dataset(data, verify=False)
    line = _fails("run", "--profile", "smoke", "--data", data, "--out", tmp_path / "run")
    assert line.startswith(f"Error: {data / 'town05' / 'seq_0001' / 'events.h5'}: sha256 differs from its record")
    # unverified, the run goes on to the next check: these frames are too small for the crop
    line = _fails("run", "--profile", "smoke", "--data", data, "--out", tmp_path / "run", "--no-verify")
    assert "sha256" not in line and "town01/seq_0000/render.zarr: its 32x16 frames are smaller than the crop 48x32 (WxH)" in line


@pytest.mark.parametrize("args, words", [
    (["--threads", "0"], "Invalid value for '--threads': 0 is not in the range 1<=x<="),
    (["--threads", "100000"], "Invalid value for '--threads': 100000 is not in the range 1<=x<="),
    (["--seed", "-1"], "Invalid value for '--seed': -1 is not in the range 0<=x<="),
    (["--seed", str(2**64)], "Invalid value for '--seed'"),
    (["--models", "ramnet,foo"], "unknown model(s) foo; choose from ramnet, e, i, ei, ei-ff"),
    (["--profile", "huge"], "Invalid value for '--profile'"),
])
def test_bad_options_are_one_line(tmp_path, args, words):
    assert words in _run(tmp_path, *args, status=2)
    assert not (tmp_path / "run").exists()


def test_cuda_without_a_gpu_is_refused(tmp_path, monkeypatch):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert _run(tmp_path, "--device", "cuda").startswith("Error: --device cuda: torch sees no CUDA GPU")


def test_profile_folder_with_a_sequence_rendered_otherwise_is_refused_before_rendering(tmp_path):
    (tmp_path / "d").mkdir()
    _manifest(tmp_path / "d", expected_render_config(SMOKE.data), complete=False)
    manifest = json.loads((tmp_path / "d" / "dataset.json").read_text())
    manifest["sequences"]["town01/seq_0000"].update(master_seed=5, render_config=expected_render_config(SMOKE.data))
    (tmp_path / "d" / "dataset.json").write_text(json.dumps(manifest))
    line = _fails("run", "--profile", "smoke", "--data", tmp_path / "d", "--out", tmp_path / "run")
    assert line.startswith(f"Error: {tmp_path / 'd' / 'town01' / 'seq_0000'}: rendered with other settings than the profile's (seed 5,")
    assert line.endswith("delete it (the run renders it again) or pass another --data")
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == ["dataset.json"]


def test_keep_frames_on_a_profile_folder_made_without_them_is_refused(tmp_path):
    (tmp_path / "d").mkdir()
    _manifest(tmp_path / "d", expected_render_config(SMOKE.data), complete=False)  # the default: fused, no frames
    line = _fails("run", "--profile", "smoke", "--data", tmp_path / "d", "--out", tmp_path / "run", "--keep-frames")
    assert line == (f"Error: --data {tmp_path / 'd'}: generated without the 500 Hz frames, which --keep-frames asks for; delete it "
                    "(the run generates it again, with frames), pass another --data, or leave out --keep-frames")
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == ["dataset.json"]


def test_a_profile_folder_from_before_keep_frames_is_still_the_profiles(tmp_path):
    """A render config recorded before the field existed kept its frames: the folder is the profile's, with frames."""
    (tmp_path / "d").mkdir()
    old = {k: v for k, v in expected_render_config(SMOKE.data).items() if k != "keep_frames"}
    _manifest(tmp_path / "d", old, complete=True)
    check_dataset(tmp_path / "d", SMOKE.data, verify=False)  # the profile's config, frames kept
    _manifest(tmp_path / "d", {**old, "seconds": 0.4}, complete=True)
    with pytest.raises(DatasetError, match="the profile needs"):
        check_dataset(tmp_path / "d", SMOKE.data, verify=False)
