"""Faults in the generator stages: a full disk, read-only, vanished or blocked folders, broken and damaged
sequences. Each ends in one message naming the file, the problem and the fix, a non-zero exit status,
no ``.partial`` left, and the data already there untouched."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import needs_gl
from test_convert_sequence import make_render
from test_tools_common import flip_a_byte, run_cli, snapshot, tmpfs

import eventsim.convert.dataset as convert_module
from eventsim.formats.events_h5 import EventsReader
from eventsim.formats.manifest import file_digest, load_manifest, record_file, save_manifest, sequence_key

KEYS = ((1, 0), (1, 1), (5, 3))
SMALL_RENDER = ["--resolution", "64x32", "--seconds", "0.2", "--lead-in", "0.2"]


def make_dataset(data: Path, keys=KEYS) -> None:
    """Small synthetic render.zarr folders, recorded in dataset.json as `eventsim render` records them."""
    manifest = load_manifest(data)
    for town, index in keys:
        key = sequence_key(town, index)
        make_render(data / key / "render.zarr", town=town, index=index, seed=10 * town + index)
        record_file(manifest, data, key, "render.zarr", {"town": town, "index": index})
    save_manifest(data, manifest)


def eventsim(*args: object) -> subprocess.CompletedProcess:
    """``python -m eventsim.cli ARGS`` in a process of its own: a crash (a segfault) shows as its exit status."""
    return subprocess.run([sys.executable, "-m", "eventsim.cli", *map(str, args)], capture_output=True, text=True, timeout=600)


def error_lines(output: str) -> list[str]:
    return [line for line in output.splitlines() if line.startswith("error: ")]


def fill(disk: Path, leave: int) -> None:
    """Fill the file system of ``disk`` until ``leave`` bytes are free."""
    st = os.statvfs(disk)
    with open(disk / "filler", "wb") as fh:
        os.posix_fallocate(fh.fileno(), 0, max(st.f_bavail * st.f_frsize - leave, 1))


def partials(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if ".partial" in p.name or ".tmp" in p.name]


# --- a full disk


def test_convert_on_a_full_disk_says_so_and_resumes(tmp_path):
    disk = tmp_path / "disk"
    disk.mkdir()
    with tmpfs(disk, "size=2m"):
        data = disk / "DATA"
        make_dataset(data, keys=((1, 0), (5, 3)))
        before = snapshot(data)
        fill(disk, leave=350 << 10)  # room for the start of an events.h5, not for its noise events
        res = eventsim("convert", data, "--shot-noise-hz", "1000")
        # HDF5 used to segfault here (exit 139) after two tracebacks, leaving events.h5.partial.
        assert res.returncode == 2, res.stderr
        assert "Traceback" not in res.stderr
        [line] = error_lines(res.stderr)
        assert "events.h5: no space left on device: free some space" in line and "rerun the same command" in line
        assert not partials(data) and snapshot(data) == before
        (disk / "filler").unlink()
        res = eventsim("convert", data, "--shot-noise-hz", "1000")
        assert res.returncode == 0, res.stderr
        manifest = json.loads((data / "dataset.json").read_text())
        for town, index in ((1, 0), (5, 3)):
            key = sequence_key(town, index)
            assert manifest["sequences"][key]["files"]["events.h5"] == file_digest(data / key / "events.h5")


def test_events_writer_claims_its_space_before_hdf5_writes(tmp_path):
    # In a process of its own: without the claim, HDF5 2.0 segfaults on the file's final close.
    disk = tmp_path / "disk"
    disk.mkdir()
    script = (
        "import sys, numpy as np\n"
        "from eventsim.formats.events_h5 import write_events\n"
        "n = 400_000\n"
        "rng = np.random.default_rng(0)\n"
        "ev = {'x': rng.integers(0, 64, n).astype(np.uint16), 'y': rng.integers(0, 32, n).astype(np.uint16),\n"
        "      't': np.sort(rng.integers(0, 10**6, n)), 'p': rng.integers(0, 2, n).astype(np.uint8)}\n"
        "try:\n"
        "    write_events(sys.argv[1], ev, width=64, height=32, attrs={})\n"
        "except OSError as exc:\n"
        "    print(exc.errno, exc.filename)\n"
    )
    with tmpfs(disk, "size=2m"):
        res = subprocess.run([sys.executable, "-c", script, str(disk / "events.h5")], capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stderr
        assert res.stdout.split() == ["28", str(disk / "events.h5")]
        assert os.listdir(disk) == []
        assert os.statvfs(disk).f_bfree == os.statvfs(disk).f_blocks  # the claimed blocks are given back


@needs_gl
def test_render_on_a_full_disk_keeps_what_was_finished(tmp_path):
    disk = tmp_path / "disk"
    disk.mkdir()
    with tmpfs(disk, "size=1m"):
        out = disk / "DATA"
        assert eventsim("render", "--town", "1", "--out", out, *SMALL_RENDER).returncode == 0
        before = snapshot(out)
        fill(disk, leave=64 << 10)
        res = eventsim("render", "--town", "1", "--sequences", "2", "--out", out, *SMALL_RENDER)
        assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr
        [line] = error_lines(res.stderr)
        assert line.startswith(f"error: {out}/town01/seq_0001/render.zarr: no space left on device")
        assert not partials(out) and snapshot(out) == before


# --- read-only, vanished, and blocked folders


def test_convert_into_a_read_only_dataset(tmp_path):
    disk = tmp_path / "disk"
    disk.mkdir()
    with tmpfs(disk, "size=1m"):
        make_dataset(disk / "DATA")
        before = snapshot(disk / "DATA")
        subprocess.run(["mount", "-o", "remount,ro", str(disk)], check=True)
        status, output = run_cli("convert", disk / "DATA")
        assert status == 2
        assert f"error: {disk / 'DATA'}: not writable (Read-only file system): make it writable" in output
        assert snapshot(disk / "DATA") == before


@needs_gl
def test_render_into_a_read_only_folder(tmp_path):
    out = tmp_path / "ro"
    out.mkdir()
    with tmpfs(out, "ro,size=64k"):
        status, output = run_cli("render", "--town", "1", "--out", out, *SMALL_RENDER)
        assert status == 2 and f"error: {out}: not writable (Read-only file system): choose another --out" in output


def test_convert_goes_on_when_a_sequence_vanishes(tmp_path, monkeypatch):
    data = tmp_path / "DATA"
    make_dataset(data)
    plan = convert_module._plan_conversions

    def plan_then_vanish(*args, **kwargs):
        out = plan(*args, **kwargs)
        shutil.rmtree(data / "town05")  # deleted while the command runs
        return out

    monkeypatch.setattr(convert_module, "_plan_conversions", plan_then_vanish)
    status, output = run_cli("convert", data)
    assert status == 2
    [line, summary] = error_lines(output)
    assert f"{data}/town05/seq_0003/render.zarr: no such render.zarr" in line and "render it again" in line
    assert summary.startswith("error: 1 of 3 sequences failed (above); 2 others are finished; after fixing them, rerun")
    manifest = json.loads((data / "dataset.json").read_text())
    assert all("events.h5" in manifest["sequences"][sequence_key(1, i)]["files"] for i in (0, 1))
    assert not partials(data)


def test_a_folder_where_events_h5_should_be(tmp_path):
    data = tmp_path / "DATA"
    make_dataset(data)
    (data / "town01/seq_0001/events.h5").mkdir()
    status, output = run_cli("convert", data)
    assert status == 2
    assert f"error: {data}/town01/seq_0001/events.h5: a folder, not an events file: move it away" in output
    assert (data / "town01/seq_0000/events.h5").is_file() and (data / "town05/seq_0003/events.h5").is_file()


@needs_gl
def test_render_goes_on_past_files_in_the_way_and_overwrite_replaces_a_file(tmp_path, monkeypatch):
    out = tmp_path / "DATA"
    (out / "town01/seq_0000").mkdir(parents=True)
    (out / "town01/seq_0000/render.zarr").write_text("not a store")
    (out / "town01/seq_0001").write_text("a file where a sequence folder should be")
    status, output = run_cli("render", "--town", "1", "--sequences", "3", "--out", out, *SMALL_RENDER)
    assert status == 2
    lines = error_lines(output)
    assert lines[0] == (f"error: {out}/town01/seq_0000/render.zarr: a file, not a render.zarr folder: rerun with --overwrite "
                        "to render it again (with --first 0 --sequences 1, only this one)")
    assert lines[1] == (f"error: {out}/town01/seq_0001: a file is where the sequence's folder should be: move it away, then rerun")
    assert lines[2].startswith("error: 2 of 3 sequences failed (above); 1 other is finished")
    assert list(json.loads((out / "dataset.json").read_text())["sequences"]) == ["town01/seq_0002"]
    # Found before any rendering: nothing is rendered for a sequence that cannot be replaced.
    import eventsim.render.sequence

    monkeypatch.setattr(eventsim.render.sequence, "render_sequence", lambda **kw: pytest.fail("rendered"))
    status, output = run_cli("render", "--town", "1", "--out", out, *SMALL_RENDER)
    assert status == 2 and "rerun with --overwrite" in output
    monkeypatch.undo()
    status, output = run_cli("render", "--town", "1", "--out", out, "--overwrite", *SMALL_RENDER)
    assert status == 0, output
    assert (out / "town01/seq_0000/render.zarr").is_dir() and not partials(out)
    assert "town01/seq_0000" in json.loads((out / "dataset.json").read_text())["sequences"]


def test_convert_with_no_dataset_here(tmp_path):
    status, output = run_cli("convert", tmp_path)
    assert status == 2
    assert f"error: {tmp_path}: no rendered sequence here (no townNN/seq_NNNN/render.zarr)" in output
    assert os.listdir(tmp_path) == []


# --- broken and damaged sequences: the others are converted, every failure is listed


def _broken_dataset(data: Path) -> dict[str, object]:
    """KEYS with (1, 0) damaged since it was recorded and (1, 1) unreadable; returns the broken stores' snapshots."""
    make_dataset(data)
    flip_a_byte(data / "town01/seq_0000/render.zarr/intensity")
    (data / "town01/seq_0001/render.zarr/zarr.json").write_text("{")
    return {key: snapshot(data / key) for key in ("town01/seq_0000", "town01/seq_0001")}


def test_convert_goes_on_past_broken_sequences_whatever_the_worker_count(tmp_path):
    manifests = []
    for workers in (1, 2):
        data = tmp_path / f"workers{workers}"
        broken = _broken_dataset(data)
        status, output = run_cli("convert", data, "--workers", workers)
        assert status == 2
        damaged, unreadable, summary = error_lines(output)
        assert damaged.startswith(f"error: {data}/town01/seq_0000/render.zarr: sha256 differs from its record in dataset.json")
        assert "--overwrite" in damaged
        assert unreadable.startswith(f"error: {data}/town01/seq_0001/render.zarr: not a zarr v3 group")
        assert "render it again (the same `eventsim render` command with --overwrite)" in unreadable
        assert "2 of 3 sequences failed" in summary
        assert {key: snapshot(data / key) for key in broken} == broken
        assert EventsReader(data / "town05/seq_0003/events.h5").attrs["town"] == 5
        assert not partials(data)
        manifests.append(json.loads((data / "dataset.json").read_text())["sequences"])
    assert manifests[0] == manifests[1]


def test_no_verify_converts_a_damaged_render(tmp_path):
    data = tmp_path / "DATA"
    make_dataset(data, keys=((1, 0),))
    flip_a_byte(data / "town01/seq_0000/render.zarr/intensity")
    assert run_cli("convert", data)[0] == 2
    status, output = run_cli("convert", data, "--no-verify")
    assert status == 0, output
    assert (data / "town01/seq_0000/events.h5").is_file()


def test_a_damaged_events_h5_is_converted_again(tmp_path, caplog):
    data = tmp_path / "DATA"
    make_dataset(data, keys=((1, 0),))
    assert run_cli("convert", data)[0] == 0
    events = data / "town01/seq_0000/events.h5"
    good = file_digest(events)
    flip_a_byte(events)
    status, output = run_cli("convert", data)
    assert status == 0, output
    assert file_digest(events) == good  # the same events, written again
    assert "differs from its record in dataset.json (changed or damaged since it was written): converting again" in caplog.text


def test_unrecorded_files_are_converted_and_recorded(tmp_path, caplog):
    data = tmp_path / "DATA"
    make_dataset(data, keys=((1, 0),))
    make_render(data / "town05/seq_0003/render.zarr", town=5, index=3)  # a render stopped before saving dataset.json
    assert run_cli("convert", data)[0] == 0
    assert "town05/seq_0003/render.zarr: not recorded in dataset.json, so not verified" in caplog.text
    # A convert stopped between the rename of events.h5 and the save of dataset.json: recorded on rerun.
    path = data / "dataset.json"
    manifest = json.loads(path.read_text())
    entry = manifest["sequences"]["town01/seq_0000"]["files"].pop("events.h5")
    path.write_text(json.dumps(manifest))
    mtime = (data / "town01/seq_0000/events.h5").stat().st_mtime_ns
    assert run_cli("convert", data)[0] == 0
    assert json.loads(path.read_text())["sequences"]["town01/seq_0000"]["files"]["events.h5"] == entry
    assert (data / "town01/seq_0000/events.h5").stat().st_mtime_ns == mtime


def test_a_listed_sequence_that_is_missing(tmp_path):
    data = tmp_path / "DATA"
    make_dataset(data)
    shutil.rmtree(data / "town01/seq_0001")
    status, output = run_cli("convert", data)
    assert status == 2
    assert f"error: {data}/town01/seq_0001/render.zarr: listed in dataset.json but missing (moved or deleted?)" in output
    assert (data / "town01/seq_0000/events.h5").is_file()


# --- the eventsim group: one line, or the traceback with --debug


def test_debug_shows_the_traceback(tmp_path):
    from click.testing import CliRunner

    from eventsim.cli import main
    from eventsim.errors import FormatError

    res = CliRunner().invoke(main, ["--debug", "convert", str(tmp_path / "nope")])
    assert isinstance(res.exception, FormatError) and res.exit_code == 1
    res = eventsim("--debug", "convert", tmp_path / "nope")
    assert "Traceback" in res.stderr and "FormatError" in res.stderr and res.returncode == 1


@pytest.mark.parametrize("errno_name, words", [("ENOSPC", "no space left on device"), ("EACCES", "permission denied"),
                                               ("EROFS", "read-only file system"), ("ENOENT", "no such file or folder")])
def test_an_os_error_is_one_line_naming_the_file(monkeypatch, tmp_path, errno_name, words):
    import errno

    import eventsim.convert.dataset

    def fail(*args, **kwargs):
        code = getattr(errno, errno_name)
        raise OSError(code, os.strerror(code), str(tmp_path / "x.h5"))

    # the command imports the stage when it runs
    monkeypatch.setattr(eventsim.convert.dataset, "convert_dataset", fail)
    status, output = run_cli("convert", tmp_path)
    assert status == 2 and output.startswith(f"error: {tmp_path / 'x.h5'}: {words}") and output.count("\n") == 1


def test_a_bug_is_one_line_that_says_so(monkeypatch, tmp_path):
    import eventsim.convert.dataset

    monkeypatch.setattr(eventsim.convert.dataset, "convert_dataset", lambda *a, **k: {}["missing"])
    status, output = run_cli("convert", tmp_path)
    assert status == 1
    assert output == ("error: internal error (KeyError: 'missing'); this is a bug in eventsim: rerun with "
                      "`eventsim --debug ...` to see the traceback, and report it\n")


def test_clicks_own_errors_keep_status_2():
    status, output = run_cli("convert", "--no-such-option")
    assert status == 2 and "Error: No such option '--no-such-option'" in output
