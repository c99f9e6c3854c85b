"""render.zarr's ``actors/`` group: written and read through eventsim.formats, checked by `eventsim validate`,
exported by `eventsim export`; files without it (format 1) read as before."""

import os
import re
import shutil

import numpy as np
import pytest
import zarr

from eventsim import open_render
from eventsim.errors import FormatError
from eventsim.formats.manifest import load_manifest, record_file, save_manifest
from eventsim.formats.render_zarr import ACTOR_KINDS, READABLE_FORMATS, RENDER_FORMAT, RenderWriter, open_actors, partial_path
from eventsim.tools.validate import validate_dataset
from scenes import CLASSES
from scenes.actors import PED_ID_BASE, ActorClass, ActorTable, SemanticClass
from test_tools_common import data, make_dataset, run_cli  # noqa: F401 (data: a fresh copy of this module's pristine)

SEQ = "town01/seq_0001"
N_CARS, N_PEDS = 3, 2


def fake_table(n_cars: int = N_CARS, n_peds: int = N_PEDS) -> ActorTable:
    """Traffic cars 0.., pedestrians PED_ID_BASE.., as the driver numbers them."""
    car = np.arange(n_cars + n_peds) < n_cars
    return ActorTable(ids=np.where(car, np.arange(len(car)), PED_ID_BASE + np.arange(len(car)) - n_cars).astype(np.int32),
                      kind=np.where(car, ActorClass.CAR, ActorClass.PEDESTRIAN).astype(np.uint8),
                      semantic=np.where(car, SemanticClass.VEHICLE, SemanticClass.PEDESTRIAN).astype(np.uint8),
                      size_m=np.where(car[:, None], [4.5, 1.8, 1.5], [0.5, 0.5, 1.75]).astype(np.float32))


def smooth_poses(n_steps: int, n_actors: int, seed: int = 0) -> np.ndarray:
    """(M, A, 4) float32: every actor on its own circle at its own speed, 1 kHz."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_steps)[:, None] / 1000.0
    centre, radius, omega = rng.uniform(-300, 300, (n_actors, 2)), rng.uniform(20, 60, n_actors), rng.uniform(-0.3, 0.3, n_actors)
    angle = omega * t
    yaw = (angle + np.sign(omega) * np.pi / 2 + np.pi) % (2 * np.pi) - np.pi
    x, y = centre[:, 0] + radius * np.cos(angle), centre[:, 1] + radius * np.sin(angle)
    return np.stack([x, y, np.full_like(x, 0.75), yaw], -1).astype(np.float32)


def add_actors(root, key: str, table: ActorTable, poses: np.ndarray) -> None:
    """Write sequence ``key`` again through RenderWriter, the same arrays plus ``table`` and ``poses``, and record its digest."""
    path = root / key / "render.zarr"
    src = open_render(path)
    arrays = {name: src[name][:] for name in ("intensity", "t_us", "rgb", "depth", "semantic", "label_t_us")}
    vehicle = {name: src[f"vehicle/{name}"][:] for name in src["vehicle"].array_keys()}
    attrs = {k: v for k, v in src.attrs.items() if k != "format"}
    attrs["classes"] = {**attrs["classes"], **{str(int(c)): CLASSES[int(c)] for c in table.semantic}}  # the tracks' classes too
    n_frames, height, width = arrays["intensity"].shape
    with RenderWriter(path, height=height, width=width, n_frames=n_frames, n_labels=len(arrays["label_t_us"]),
                      n_vehicle=len(vehicle["t_us"]), attrs=attrs, actors=table) as w:
        for k, t in enumerate(arrays["t_us"]):
            w.add_frame(int(t), arrays["intensity"][k])
        for k, t in enumerate(arrays["label_t_us"]):
            w.add_label(int(t), arrays["rgb"][k], arrays["depth"][k], arrays["semantic"][k])
        for k, t in enumerate(vehicle["t_us"]):
            w.add_vehicle(int(t), {name: v[k] for name, v in vehicle.items() if name != "t_us"})
            w.add_actors(poses[k])
    manifest = load_manifest(root)
    record_file(manifest, root, key, "render.zarr", {})
    save_manifest(root, manifest)


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    """The tools' synthetic dataset, with actor tracks in SEQ only (the others stand for files without them)."""
    root = tmp_path_factory.mktemp("actors") / "DATA"
    make_dataset(root)
    add_actors(root, SEQ, fake_table(), smooth_poses(200, N_CARS + N_PEDS))
    return root


def _damage(data, name: str, index: tuple, value) -> None:
    """Set ``actors/{name}[index]`` of SEQ to ``value`` and record the new digest, as a faulty writer would."""
    arr = zarr.open_group(data / SEQ / "render.zarr", mode="r+")[f"actors/{name}"]
    values = arr[:]
    values[index] = value
    arr[:] = values
    manifest = load_manifest(data)
    record_file(manifest, data, SEQ, "render.zarr", {})
    save_manifest(data, manifest)


def _problems(data) -> list[str]:
    return [str(p) for p in validate_dataset(data, checksums=False)]


# --- writing and reading


def test_round_trip_through_the_writer_and_the_reader(pristine):
    root = open_render(pristine / SEQ / "render.zarr")
    assert root.attrs["format"] == RENDER_FORMAT == READABLE_FORMATS[-1]
    tracks = open_actors(root)
    table = fake_table()
    np.testing.assert_array_equal(tracks.ids, table.ids)
    assert tracks.ids.tolist() == [0, 1, 2, PED_ID_BASE, PED_ID_BASE + 1]
    np.testing.assert_array_equal(tracks.kind, table.kind)
    np.testing.assert_array_equal(tracks.semantic, table.semantic)
    np.testing.assert_array_equal(tracks.size_m, table.size_m)
    assert tracks.kinds == {0: "car", 1: "pedestrian"} and ACTOR_KINDS == {"0": "car", "1": "pedestrian"}
    # one row per vehicle step, in the vehicle clock's order
    assert tracks.pose.shape == (root["vehicle/t_us"].shape[0], 5, 4) and tracks.pose.dtype == np.float32
    np.testing.assert_array_equal(tracks.pose[:], smooth_poses(200, 5))


def test_files_without_actors_read_as_before(data):
    """A format 1 file (before the group existed) and a file written without a table open, and say they have no actors."""
    path = data / "town01/seq_0000/render.zarr"
    zarr.open_group(path, mode="r+").attrs["format"] = "eventsim-render/1"
    manifest = load_manifest(data)
    record_file(manifest, data, "town01/seq_0000", "render.zarr", {})
    save_manifest(data, manifest)
    assert open_actors(open_render(path)) is None
    assert open_actors(open_render(data / "town05/seq_0000/render.zarr")) is None
    assert validate_dataset(data) == []


def test_poses_are_stored_compactly(pristine):
    """Time-fastest with bit shuffle: a smooth track compresses far below its raw 16 bytes per actor and step."""
    path = pristine / SEQ / "render.zarr" / "actors" / "pose"
    stored = sum(p.stat().st_size for p in path.rglob("*") if p.is_file() and p.name != "zarr.json")
    assert stored < 0.36 * 200 * 5 * 16  # the default codecs store 0.43 of it


@pytest.mark.parametrize("field, index, value, words", [
    ("ids", 1, 0, "actors/id repeats id(s) [0]"),
    ("size_m", (2, 1), 0.0, "actors/size_m of 1 actor(s) is not finite and > 0 (first: id 2)"),
    ("size_m", (4, 2), np.nan, "actors/size_m of 1 actor(s) is not finite and > 0 (first: id 1001)"),
    ("kind", 0, 7, "actors/kind has unknown value(s) [7]"),
])
def test_the_writer_refuses_a_bad_table(tmp_path, field, index, value, words):
    table = fake_table()
    getattr(table, field)[index] = value
    path = tmp_path / "town01/seq_0000/render.zarr"
    with pytest.raises(FormatError, match=re.escape(words)):
        RenderWriter(path, height=2, width=2, n_frames=1, n_labels=1, n_vehicle=1, attrs={}, actors=table)
    assert not tmp_path.joinpath("town01").exists()


def test_the_writer_refuses_bad_poses_and_leaves_nothing(tmp_path):
    path = tmp_path / "render.zarr"
    poses = smooth_poses(3, 5)
    with pytest.raises(FormatError, match="actors/pose row 1 is not finite"):
        with RenderWriter(path, height=2, width=2, n_frames=1, n_labels=1, n_vehicle=3, attrs={}, actors=fake_table()) as w:
            w.add_actors(poses[0])
            w.add_actors(np.where(np.arange(4) == 3, np.nan, poses[1]))
    with pytest.raises(FormatError, match=r"actors/pose: row of dtype float32 and shape \(4, 4\)"):
        with RenderWriter(path, height=2, width=2, n_frames=1, n_labels=1, n_vehicle=3, attrs={}, actors=fake_table()) as w:
            w.add_actors(poses[0, :4])
    with pytest.raises(FormatError, match="actors/pose has 0 of 3 rows"):
        with RenderWriter(path, height=2, width=2, n_frames=1, n_labels=1, n_vehicle=3, attrs={}, actors=fake_table()) as w:
            w.add_frame(0, np.zeros((2, 2), np.uint8))
            w.add_label(0, np.zeros((2, 2, 3), np.uint8), np.ones((2, 2), np.float32), np.zeros((2, 2), np.uint8))
            for k in range(3):
                w.add_vehicle(k * 1000, {name: v[k] for name, v in _vehicle(3).items()})
    assert not path.exists() and not partial_path(path).exists()


def _vehicle(n: int) -> dict[str, np.ndarray]:
    from eventsim.formats.render_zarr import VEHICLE_FIELDS

    return {name: np.zeros((n, *shape), dtype) for name, (dtype, shape) in VEHICLE_FIELDS.items()}


def test_no_actors_is_a_table_of_none(tmp_path):
    """A world with no traffic and no pedestrians: an empty group, still a sound file."""
    path = tmp_path / "render.zarr"
    with RenderWriter(path, height=2, width=2, n_frames=1, n_labels=1, n_vehicle=2, attrs={}, actors=fake_table(0, 0)) as w:
        w.add_frame(0, np.zeros((2, 2), np.uint8))
        w.add_label(0, np.zeros((2, 2, 3), np.uint8), np.ones((2, 2), np.float32), np.zeros((2, 2), np.uint8))
        for k in range(2):
            w.add_vehicle(k * 1000, {name: v[k] for name, v in _vehicle(2).items()})
            w.add_actors(np.zeros((0, 4), np.float32))
    tracks = open_actors(open_render(path))
    assert tracks.ids.shape == (0,) and tracks.pose.shape == (2, 0, 4)


# --- eventsim validate


def test_validate_passes_a_sound_dataset_with_actors(pristine):
    code, out = run_cli("validate", pristine)
    assert code == 0 and out.strip().endswith("OK"), out


def test_validate_reports_every_actor_problem(data):
    _damage(data, "id", (4,), 1)
    _damage(data, "size_m", (0, 2), -1.0)
    _damage(data, "semantic", (0,), 99)
    _damage(data, "pose", (17, 3, 0), np.inf)
    where = f"{data / SEQ / 'render.zarr'}: "
    problems = _problems(data)
    for words in ("actors/id repeats id(s) [1]", "actors/size_m of 1 actor(s) is not finite and > 0 (first: id 0)",
                  "actors/semantic has class id(s) [99] not in the classes attribute",
                  "actors/pose has 1 pose(s) with NaN or infinite values (first at vehicle step 17)"):
        assert where + words in problems, problems
    with pytest.raises(FormatError, match=r"actors/id repeats id\(s\) \[1\]"):  # the reader stops at the first
        open_render(data / SEQ / "render.zarr")


def test_validate_checks_the_actor_arrays_against_the_schema(data):
    group = zarr.open_group(data / SEQ / "render.zarr", mode="r+")
    del group["actors/pose"]
    group.create_array("actors/pose", shape=(150, 5, 4), dtype=np.float64, fill_value=0)
    shutil.rmtree(data / SEQ / "render.zarr" / "actors" / "kind")
    problems = _problems(data)
    where = f"{data / SEQ / 'render.zarr'}: "
    assert where + "actors/pose has dtype float64, expected float32" in problems, problems
    assert where + "actors/pose has shape (150, 5, 4), expected (200, 5, 4)" in problems, problems
    assert where + "array 'actors/kind' is missing" in problems, problems
    assert not any("town01/seq_0000" in p or "town05" in p for p in problems), problems  # the files without actors are sound


# --- eventsim export


def test_export_writes_actors_a_plain_numpy_reads(pristine, tmp_path):
    code, out = run_cli("export", "--format", "eventscape", "--no-verify", pristine, tmp_path / "ES")
    assert code == 0, out
    src = open_render(pristine / SEQ / "render.zarr")
    got = np.load(tmp_path / "ES/train/Town01/sequence_1/actors/data/actors.npz", allow_pickle=False)
    assert sorted(got.files) == ["frame_rows", "id", "kind", "kind_names", "pose", "semantic", "size_m", "t_us"]
    tracks = open_actors(src)
    for name, want in (("id", tracks.ids), ("kind", tracks.kind), ("semantic", tracks.semantic), ("size_m", tracks.size_m),
                       ("pose", tracks.pose[:]), ("t_us", src["vehicle/t_us"][:])):
        np.testing.assert_array_equal(got[name], want, err_msg=name)
        assert got[name].dtype == want.dtype, name
    assert got["kind_names"][got["kind"]].tolist() == ["car"] * N_CARS + ["pedestrian"] * N_PEDS
    # frame N of the export is label N: its actors are the row at the label's time
    np.testing.assert_array_equal(got["t_us"][got["frame_rows"]], src["label_t_us"][:])
    stamps = np.loadtxt(tmp_path / "ES/train/Town01/sequence_1/actors/data/timestamps.txt", ndmin=2)
    np.testing.assert_array_equal(np.round(stamps[:, 1] * 1e6).astype(np.int64), src["vehicle/t_us"][:])
    # a sequence without actor tracks gets no actors folder
    assert "actors" not in os.listdir(tmp_path / "ES/train/Town01/sequence_0")
