"""`eventsim validate` on fresh synthetic data and on deliberately damaged copies."""

import shutil
from pathlib import Path

import h5py
import hdf5plugin  # noqa: F401
import numpy as np
import pytest
from click.testing import CliRunner

from eventsim import open_render
from eventsim.cli import main
from eventsim.errors import FormatError
from eventsim.formats.checks import OrderViolation, order_violation
from eventsim.tools.validate import validate_dataset
from test_tools_common import data, flip_a_byte, pristine  # noqa: F401 (fixtures)

SEQ = "town01/seq_0001"


def _validate(root):
    result = CliRunner().invoke(main, ["validate", str(root)])
    return result.exit_code, result.output


def test_fresh_dataset_passes(pristine):
    code, out = _validate(pristine)
    assert code == 0, out
    assert out.strip().endswith("OK")


def test_flipped_byte_in_a_zarr_chunk(data):
    flip_a_byte(data / SEQ / "render.zarr" / "intensity")
    code, out = _validate(data)
    assert code == 1
    assert f"{data / SEQ / 'render.zarr'}: sha256" in out and "content changed" in out


def test_truncated_events_file(data):
    path = data / SEQ / "events.h5"
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    code, out = _validate(data)
    assert code == 1
    lines = [line for line in out.splitlines() if line.startswith(str(path))]
    assert any("size" in line and "truncated" in line for line in lines), out
    assert any("not a readable HDF5 file" in line for line in lines), out


def test_missing_array(data):
    shutil.rmtree(data / SEQ / "render.zarr" / "rgb")
    code, out = _validate(data)
    assert code == 1
    assert f"{data / SEQ / 'render.zarr'}: array 'rgb' is missing" in out


def test_unsorted_events(data):
    path = data / SEQ / "events.h5"
    with h5py.File(path, "r+") as f:
        t = f["events/t"][:]
        t[10], t[500] = t[500], t[10]
        f["events/t"][:] = t
    problems = [str(p) for p in validate_dataset(data)]
    assert any(p.startswith(f"{path}: events/t is not sorted") for p in problems), problems
    assert any("ms_to_idx is wrong" in p for p in problems), problems
    assert any(p.startswith(f"{path}: ") and "in dataset.json" in p for p in problems), problems  # size or sha256


def test_every_problem_is_reported(data):
    """Damage in two sequences and two files: all of it is listed, not just the first."""
    shutil.rmtree(data / "town05/seq_0000/render.zarr/vehicle/speed")
    with h5py.File(data / SEQ / "events.h5", "r+") as f:
        x = f["events/x"][:]
        x[3] = 999
        f["events/x"][:] = x
        del f["events/p"]
    (data / "town05/seq_0001/events.h5").unlink()
    problems = [str(p) for p in validate_dataset(data, checksums=False)]
    assert any("array 'vehicle/speed' is missing" in p for p in problems), problems
    assert any("events/x: 1 value(s) out of bounds (must be < width 32)" in p for p in problems), problems
    assert any("dataset 'events/p' is missing" in p for p in problems), problems
    assert any(p == f"{data / 'town05/seq_0001/events.h5'}: listed in dataset.json but missing" for p in problems), problems


def test_schema_content_checks(data):
    import zarr

    root = zarr.open_group(data / SEQ / "render.zarr", mode="r+")
    t = root["label_t_us"][:]
    t[2] = t[2] + 1  # not a frame time
    root["label_t_us"][:] = t
    d = root["depth"][0]
    d[0, 0] = np.nan
    root["depth"][0] = d
    problems = [str(p) for p in validate_dataset(data, checksums=False)]
    assert any("label time(s) are not frame times" in p for p in problems), problems
    assert any(p.startswith(f"{data / SEQ / 'render.zarr'}: depth has 1 value(s) that are NaN") for p in problems), problems


def test_unlisted_sequence_and_leftover_partial(data):
    shutil.copytree(data / SEQ, data / "town02/seq_0000")
    (data / SEQ / "events.h5.partial").write_bytes(b"half")
    problems = [str(p) for p in validate_dataset(data)]
    assert f"{data / 'town02/seq_0000'}: sequence folder is not listed in dataset.json" in problems
    assert any(p.startswith(f"{data / SEQ / 'events.h5.partial'}: leftover partial output") for p in problems), problems


def test_validate_and_the_reader_find_the_same_order_violation(data):
    """One check: validate reports what open_render raises, at the same index."""
    import zarr

    path = data / SEQ / "render.zarr"
    root = zarr.open_group(path, mode="r+")
    t = root["vehicle/t_us"][:]
    t[7] = t[6]
    root["vehicle/t_us"][:] = t
    problems = [str(p) for p in validate_dataset(data, checksums=False)]
    assert f"{path}: vehicle/t_us is not strictly increasing: 1 violation(s), first at index 7 ({t[6]} -> {t[6]})" in problems, problems
    with pytest.raises(FormatError, match=rf"vehicle/t_us is not strictly increasing \(index 7: {t[6]} -> {t[6]}\)"):
        open_render(path)


def test_order_violation_indexes_the_chunk_and_does_not_wrap_unsigned():
    assert order_violation(np.array([5, 6]), before=5) == OrderViolation(1, 0, 5, 5)
    assert order_violation(np.array([3, 2, 4], np.uint32), strict=False) == OrderViolation(1, 1, 3, 2)  # uint32 2 - 3 is 2^32 - 1
    assert order_violation(np.array([3, 3, 4], np.uint32), strict=False) is None
    assert order_violation(np.array([1.0, np.nan, 2.0])).count == 2


# --- nothing outside the dataset is opened or hashed


@pytest.fixture
def opened(monkeypatch):
    """Every path validate hashes or opens, recorded (resolved)."""
    import eventsim.tools.validate as v

    paths = []
    for name in ("file_digest", "open_render_group", "open_events_file"):
        real = getattr(v, name)

        def spy(path, *args, _real=real, **kwargs):
            paths.append(Path(path).resolve())
            return _real(path, *args, **kwargs)

        monkeypatch.setattr(v, name, spy)
    return paths


def _outside(paths, root):
    return [p for p in paths if p != root.resolve() and root.resolve() not in p.parents]


@pytest.mark.parametrize("what", ["events.h5", "render.zarr", "sequence", "chunk"])
def test_a_symlink_out_of_the_dataset_is_reported_and_not_followed(data, tmp_path, opened, what):
    outside = tmp_path / "outside"
    outside.mkdir()
    link = {"events.h5": data / SEQ / "events.h5", "render.zarr": data / SEQ / "render.zarr", "sequence": data / SEQ,
            "chunk": data / SEQ / "render.zarr" / "depth" / "c" / "0" / "0" / "0"}[what]
    target = outside / link.name
    shutil.move(link, target)
    link.symlink_to(target)
    problems = [str(p) for p in validate_dataset(data)]
    assert f"{link}: symbolic link to {target}, outside the dataset folder; not followed (copy what it points to into the dataset)" in problems, problems
    assert _outside(opened, data) == []
    assert any(str(p).startswith(str(data.resolve() / "town05/seq_0001")) for p in opened)  # the other sequences are still checked


def test_manifest_paths_out_of_the_dataset_are_not_opened(data, tmp_path, opened):
    import json

    secret = tmp_path / "secret"
    secret.mkdir()
    (secret / "events.h5").write_bytes(b"not yours")
    manifest = json.loads((data / "dataset.json").read_text())
    manifest["sequences"]["../secret"] = {"files": {"events.h5": {"size": 9, "sha256": "0" * 64}}}
    manifest["sequences"][SEQ]["files"]["../../../secret/events.h5"] = {"size": 9, "sha256": "0" * 64}
    (data / "dataset.json").write_text(json.dumps(manifest))
    code, out = _validate(data)
    assert code == 1
    assert "sequence key '../secret' is not of the form townNN/seq_NNNN" in out and "is not a plain file name" in out
    assert _outside(opened, data) == []


def test_symlinks_inside_the_dataset_are_fine(data, opened):
    (data / "town09").symlink_to(data / "town01")  # leads to a folder inside: not a problem of confinement
    problems = [str(p) for p in validate_dataset(data)]
    assert not any("outside the dataset folder" in p for p in problems), problems
