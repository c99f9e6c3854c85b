"""``render.zarr``: the frames, labels, vehicle state and actor tracks of one sequence (docs/FORMAT.md).

This module is the only place that knows the layout: :class:`RenderWriter` writes it,
:func:`open_render` reads and validates it, :func:`open_actors` reads the optional ``actors/``
group, :func:`has_frames` says whether the 500 Hz gray frames were kept and :func:`label_gray` gives
the gray image at label times either way. A sequence is written into ``render.zarr.partial`` and
renamed to ``render.zarr`` only once every array is complete, so a reader (or a resumed run) never
sees half a sequence.
"""

import shutil
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from zarr.codecs import BloscCodec, BloscShuffle, TransposeCodec, ZstdCodec
from zarr.codecs.numcodecs import BitRound, Delta
from zarr.errors import ZarrUserWarning

from eventsim.errors import FormatError
from eventsim.formats.checks import check_strictly_increasing
from scenes.actors import ActorClass, ActorTable

__all__ = [
    "RENDER_FORMAT",
    "READABLE_FORMATS",
    "DEPTH_KEEPBITS",
    "DEPTH_REL_ERROR",
    "depth_rel_error",
    "RENDER_NAME",
    "VEHICLE_FIELDS",
    "ACTORS",
    "ACTOR_FIELDS",
    "ACTOR_KINDS",
    "render_schema",
    "has_frames",
    "weather_preset",
    "gray_of_rgb",
    "label_gray",
    "invalid_depth",
    "actor_table_problems",
    "ActorTracks",
    "open_actors",
    "RenderWriter",
    "open_render",
    "open_render_group",
    "partial_path",
    "remove_path",
]

# Format 2 added the optional ``actors/`` group; a format 1 file reads as one without it. Format 3
# made ``intensity`` optional (the ``frames`` attribute says whether it is there) and changed codecs
# (lossless: every format reads as the same arrays). Format 4 stores ``depth`` rounded to
# DEPTH_KEEPBITS mantissa bits (relative error at most DEPTH_REL_ERROR, the ``depth_rel_error``
# attribute) and ``rgb`` through a byte delta; every other array as in format 3.
RENDER_FORMAT = "eventsim-render/4"
READABLE_FORMATS = ("eventsim-render/1", "eventsim-render/2", "eventsim-render/3", RENDER_FORMAT)
_FRAMES_FORMATS = ("eventsim-render/3", RENDER_FORMAT)  # the formats with a ``frames`` attribute
RENDER_NAME = "render.zarr"

VEHICLE_FIELDS = {
    "position": (np.float64, (3,)),
    "quat_wxyz": (np.float64, (4,)),
    "lin_vel": (np.float64, (3,)),
    "ang_vel": (np.float64, (3,)),
    "speed": (np.float32, ()),
    "steer": (np.float32, ()),
    "throttle": (np.float32, ()),
    "brake": (np.float32, ()),
}
ACTORS = "actors"
# The actor table, one row per actor; ``actors/pose`` adds (M, A, 4) float32 x, y, z, yaw per vehicle step.
ACTOR_FIELDS = {
    "id": (np.int32, ()),
    "kind": (np.uint8, ()),
    "semantic": (np.uint8, ()),
    "size_m": (np.float32, (3,)),
}
ACTOR_KINDS = {str(int(c)): c.name.lower() for c in ActorClass}  # the ``kinds`` attribute of actors/
# Frames per chunk: one chunk of intensity is 50 x 512 x 256 = 6.5 MB before compression, a
# tenth of a second at 500 Hz, which keeps the writer's buffer and a reader's window small.
_FRAMES_PER_CHUNK = 50
_LABELS_PER_CHUNK = 5
_VEHICLE_PER_CHUNK = 10_000
# One second of poses at 1 kHz: 50 actors make 0.8 MB before compression.
_POSES_PER_CHUNK = 1000
# numcodecs' delta and bitround are outside the zarr 3 specification and zarr says so each time such
# an array opens; zarr-python reads them with numcodecs, its own dependency (docs/FORMAT.md, "Storage").
warnings.filterwarnings("ignore", message="Numcodecs codecs are not in the Zarr version 3 specification", category=ZarrUserWarning)
# Depth keeps 13 of float32's 23 mantissa bits: a value d reads back as d' with |d' - d| <= 2^-14 d
# (6.1e-5 relative: 6 mm at 100 m), rounded to nearest, so the order of values is kept and any value
# with at most 13 mantissa bits (integers up to 16384, 1000 m among them) reads back exactly.
DEPTH_KEEPBITS = 13
DEPTH_REL_ERROR = 2.0 ** -(DEPTH_KEEPBITS + 1)
# Every layout below was chosen by measurement on 512x256 renders (perf/bench_storage.py, docs/FORMAT.md).
# zstd level 1 inside Blosc with byte shuffle: about as fast as writing raw, several times smaller.
_COMPRESSORS = (BloscCodec(cname="zstd", clevel=1, shuffle=BloscShuffle.shuffle),)
_LAYOUTS: dict[str, dict[str, Any]] = {
    # Each pixel's 50 samples side by side (time last), as differences from the previous one
    # (mod 256): neighbouring frames differ by a fraction of a pixel's motion, so most are 0 or
    # +-1. On a town-1 drive 2.7x smaller than format 2's layout; decoding costs 37 against 16 ms per chunk.
    "intensity": {"filters": (TransposeCodec(order=(1, 2, 0)), Delta(dtype="|u1")), "compressors": (ZstdCodec(level=1),)},
    # 25 label images a second: zstd's higher levels cost little there and find the repeats a
    # shuffle cannot (one-byte values). rgb first takes each byte as its difference from the byte
    # before it (mod 256): the same pixel's previous channel, or the previous pixel's last; 8% (0-12%)
    # smaller than zstd 9 alone at the same encoding cost. Colour planes apart, with or without a
    # delta along the rows (PNG's "Sub"), measured 10-55% larger than this.
    "rgb": {"filters": (Delta(dtype="|u1"),), "compressors": (ZstdCodec(level=9),)},
    "semantic": {"compressors": (ZstdCodec(level=9),)},
    # float32 rounded to DEPTH_KEEPBITS mantissa bits (numcodecs' BitRound: to nearest, ties to even;
    # the bits dropped become zeros), then the byte shuffle groups exponents and high mantissa bytes,
    # and one Blosc block per chunk (4 MiB) lets zstd see all of it: 4.7-13x smaller than format 3's
    # lossless depth (docs/FORMAT.md, "Storage"). Used only where max_depth_m survives the rounding
    # exactly (_depth_codecs).
    "depth": {"filters": (BitRound(keepbits=DEPTH_KEEPBITS),),
              "compressors": (BloscCodec(cname="zstd", clevel=4, shuffle=BloscShuffle.shuffle, blocksize=4 << 20),)},
    # Poses time-fastest (actor, coordinate, time) and bit-shuffled: a smooth track's high bits
    # repeat from one millisecond to the next, so this is 2.5-3x smaller than the default (0.14
    # against 0.34 MB per second of driving for 50 actors).
    f"{ACTORS}/pose": {"filters": (TransposeCodec(order=(1, 2, 0)),),
                       "compressors": (BloscCodec(cname="zstd", clevel=1, shuffle=BloscShuffle.bitshuffle),)},
}

# Depth chunk when it cannot be rounded (max_depth_m would not survive it): format 3's lossless layout.
_LOSSLESS_DEPTH = {"compressors": (BloscCodec(cname="zstd", clevel=3, shuffle=BloscShuffle.shuffle),)}


def _survives_rounding(value: float) -> bool:
    """Whether float32 ``value`` has at most DEPTH_KEEPBITS mantissa bits, so that rounding leaves it exactly as it is."""
    bits = int(np.array(value, np.float32).view(np.uint32))
    return bits & ((1 << (23 - DEPTH_KEEPBITS)) - 1) == 0


def _depth_codecs(max_depth_m: Any) -> tuple[dict[str, Any], float]:
    """The depth layout for a render with ``max_depth_m`` (None: not given), and the relative error bound it keeps.

    Rounding is monotonic, so with max_depth_m exactly representable no value at or below it reads
    above it, and the sky (written as exactly max_depth_m) reads exactly max_depth_m. A max_depth_m
    with more mantissa bits (333.3, say) would not, so such a render keeps its depth lossless.
    """
    if max_depth_m is None or (isinstance(max_depth_m, (int, float)) and _survives_rounding(float(max_depth_m))):
        return _LAYOUTS["depth"], DEPTH_REL_ERROR
    return _LOSSLESS_DEPTH, 0.0


def depth_rel_error(root: zarr.Group) -> float:
    """The bound on |stored - rendered| / rendered of the file's depth: its ``depth_rel_error`` attribute, 0 (lossless) before format 4."""
    return float(root.attrs.get("depth_rel_error", 0.0))


def invalid_depth(depth_m: np.ndarray, max_depth_m: float | None = None) -> np.ndarray:
    """Where ``depth`` breaks the format's rule: NaN, infinite, <= 0, or (if given) above ``max_depth_m``.

    The render writes depth in (0, max_depth_m]; a reader that finds anything else has a damaged file.
    """
    bad = ~np.isfinite(depth_m) | (depth_m <= 0)
    return bad if max_depth_m is None else bad | (depth_m > max_depth_m)


def partial_path(path: Path) -> Path:
    """Where a sequence is written before it is complete."""
    path = Path(path)
    return path.with_name(path.name + ".partial")


def render_schema(n_frames: int, n_labels: int, n_vehicle: int, height: int, width: int,
                  n_actors: int | None = None, *, frames: bool = True) -> dict[str, tuple[Any, tuple[int, ...]]]:
    """Every array of render.zarr: name -> (dtype, shape), in writing order (docs/FORMAT.md).

    The one definition of the layout: the writer creates these arrays, :func:`open_render` and
    ``eventsim validate`` check against them. ``n_actors`` None: a file without the optional
    ``actors/`` group. ``frames`` False: a file without ``intensity``; its frame clock ``t_us``
    stays (the events were made at those times).
    """
    schema: dict[str, tuple[Any, tuple[int, ...]]] = {"intensity": (np.uint8, (n_frames, height, width))} if frames else {}
    schema |= {
        "t_us": (np.int64, (n_frames,)),
        "rgb": (np.uint8, (n_labels, height, width, 3)),
        "depth": (np.float32, (n_labels, height, width)),
        "semantic": (np.uint8, (n_labels, height, width)),
        "label_t_us": (np.int64, (n_labels,)),
        "vehicle/t_us": (np.int64, (n_vehicle,)),
    }
    for name, (dtype, trailing) in VEHICLE_FIELDS.items():
        schema[f"vehicle/{name}"] = (dtype, (n_vehicle, *trailing))
    if n_actors is not None:
        for name, (dtype, trailing) in ACTOR_FIELDS.items():
            schema[f"{ACTORS}/{name}"] = (dtype, (n_actors, *trailing))
        schema[f"{ACTORS}/pose"] = (np.float32, (n_vehicle, n_actors, 4))
    return schema


def has_frames(root: zarr.Group) -> bool:
    """Whether the render kept its gray frames (``intensity``): always before format 3; formats 3 and 4 record it as ``frames``.

    Trusts the attribute: :func:`open_render` has checked that the array is there exactly when it says so.
    """
    return root.attrs.get("format") not in _FRAMES_FORMATS or root.attrs.get("frames") is not False


def weather_preset(attrs: Mapping[str, Any]) -> str | None:
    """The weather preset's name in a render's attributes (``weather.name``); None where they name none."""
    weather = attrs.get("weather")
    name = weather.get("name") if isinstance(weather, dict) else None
    return str(name) if name else None


def gray_of_rgb(rgb: np.ndarray) -> np.ndarray:
    """Gray = 0.299 R + 0.587 G + 0.114 B, rounded, for (..., H, W, 3) uint8 RGB (OpenCV's fixed-point BT.601).

    The format's rule: the gray frame at a label time is this of that label's ``rgb``, which is
    how a reader gets it from a file without frames (:func:`label_gray`).
    """
    import cv2  # a reader of the arrays alone (eventsim convert) starts without OpenCV

    rgb = np.ascontiguousarray(rgb)
    if rgb.ndim == 3:
        return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    # a per-pixel rule: the images stacked as one tall image give the same bytes
    flat = cv2.cvtColor(rgb.reshape(-1, *rgb.shape[-2:]), cv2.COLOR_RGB2GRAY)
    return flat.reshape(rgb.shape[:-1])


def label_gray(root: zarr.Group, labels: np.ndarray) -> np.ndarray:
    """(n, H, W) uint8: the gray frame at each of the label indices ``labels``, with or without kept frames.

    Computed from ``rgb`` (:func:`gray_of_rgb`), equal by construction to ``intensity`` at the
    label's frame, and cheaper to read: a 5-label rgb chunk against a 50-frame intensity chunk.
    """
    labels = np.asarray(labels, dtype=np.int64).reshape(-1)
    rgb = root["rgb"]
    if len(labels) == 0:
        return np.zeros((0, *rgb.shape[1:3]), np.uint8)
    return gray_of_rgb(rgb.get_orthogonal_selection((labels,)))


def actor_table_problems(ids: np.ndarray, kind: np.ndarray, size_m: np.ndarray) -> list[str]:
    """What breaks the format's rules for an actor table: ids repeated, kinds unknown, box sizes not finite and > 0.

    The writer and the reader raise the first; ``eventsim validate`` reports them all.
    """
    problems = []
    unique, counts = np.unique(ids, return_counts=True)
    if (counts > 1).any():
        problems.append(f"{ACTORS}/id repeats id(s) {unique[counts > 1].tolist()}")
    unknown = sorted(set(np.asarray(kind).tolist()) - {int(k) for k in ACTOR_KINDS})
    if unknown:
        problems.append(f"{ACTORS}/kind has unknown value(s) {unknown} (known: {ACTOR_KINDS})")
    bad = ~(np.isfinite(size_m) & (size_m > 0)).all(axis=-1)
    if bad.any():
        problems.append(f"{ACTORS}/size_m of {int(bad.sum())} actor(s) is not finite and > 0 (first: id {int(ids[bad][0])})")
    return problems


def _rows_per_chunk(name: str, shape: tuple[int, ...]) -> int:
    if name == f"{ACTORS}/pose":
        return _POSES_PER_CHUNK
    if len(shape) < 3:
        return _VEHICLE_PER_CHUNK
    return _FRAMES_PER_CHUNK if name == "intensity" else _LABELS_PER_CHUNK


def _codecs(name: str, max_depth_m: Any = None) -> dict[str, Any]:
    """The filters and compressors of array ``name``: its own layout, else Blosc zstd-1 (clocks, vehicle, actor table).

    ``max_depth_m`` (the render's attribute) decides whether depth is rounded (:func:`_depth_codecs`).
    """
    if name == "depth":
        return _depth_codecs(max_depth_m)[0]
    return _LAYOUTS.get(name, {"compressors": _COMPRESSORS})


def _chunks(name: str, shape: tuple[int, ...]) -> tuple[int, ...]:
    """Whole rows along the first axis; every other axis whole (at least 1: zarr refuses an empty chunk)."""
    return (_rows_per_chunk(name, shape), *(max(1, n) for n in shape[1:]))


def remove_path(path: Path) -> None:
    """Delete whatever is at ``path``: a folder tree, a file, or a symlink (never the symlink's target)."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


def _os_error_naming(path: Path, exc: OSError) -> OSError:
    """``exc`` again, naming ``path``: zarr names a chunk file inside the partial store, or nothing."""
    return OSError(exc.errno, exc.strerror or str(exc), str(path))


class _BufferedArray:
    """Appends rows to a zarr array of known final length, one whole chunk at a time."""

    def __init__(self, array: zarr.Array, chunk: int, store: Path):
        self.array = array
        self.chunk = chunk
        self.store = store
        self.rows: list[np.ndarray] = []
        self.written = 0
        # zarr's properties cost about a microsecond each: read once, checked at every vehicle step
        self.dtype, self.row_shape, self.length = array.dtype, array.shape[1:], array.shape[0]

    @property
    def filled(self) -> int:
        """Rows appended so far, written or buffered."""
        return self.written + len(self.rows)

    def append(self, row: np.ndarray) -> None:
        row = np.asarray(row)
        if row.dtype != self.dtype or row.shape != self.row_shape:
            raise FormatError(f"{self.array.path}: row of dtype {row.dtype} and shape {row.shape} does not match "
                              f"{self.dtype} {self.row_shape}")
        if self.filled >= self.length:
            raise FormatError(f"{self.array.path}: more rows than the {self.length} declared")
        self.rows.append(row)
        if len(self.rows) == self.chunk:
            self.flush()

    def flush(self) -> None:
        if self.rows:
            n = len(self.rows)
            try:
                self.array[self.written : self.written + n] = np.stack(self.rows)
            except OSError as exc:  # a full disk, a vanished folder
                raise _os_error_naming(self.store, exc) from exc
            self.written += n
            self.rows = []

    def trim(self) -> None:
        """Shrink the array to the rows written (call after :meth:`flush`): its length was an upper bound."""
        self.array.resize((self.written, *self.row_shape))
        self.length = self.written


class RenderWriter:
    """Writes one sequence's ``render.zarr``; use as a context manager.

    The lengths of the three clocks are declared up front (a sequence's duration and rates fix
    them), rows are appended in time order, and :meth:`close` checks that every array is full
    and timestamps strictly increase, then renames the partial folder into place. Leaving the
    ``with`` block through an exception deletes the partial folder.

    Args:
        path: the final ``.../render.zarr``.
        height, width: image size in pixels.
        n_frames: intensity frames (render rate x duration); with ``trim_frames`` the most there can be.
        n_labels: rgb/depth/semantic frames (label rate x duration).
        n_vehicle: vehicle states (physics rate x duration).
        attrs: group attributes (town, seed, rates, camera, config...); ``format`` is added here.
        actors: the sequence's actors, whose poses :meth:`add_actors` adds at every vehicle step;
            None writes no ``actors/`` group.
        frames: False writes no ``intensity`` (the events were made as the frames were rendered):
            :meth:`add_frame` then records the frame's time only.
        trim_frames: ``n_frames`` is an upper bound (adaptive frame timing): :meth:`close` keeps the
            frames added (``t_us``, ``intensity``) and requires every other array full.

    Raises:
        FormatError: ``actors`` breaks the format's rules (:func:`actor_table_problems`).
    """

    def __init__(self, path: Path, *, height: int, width: int, n_frames: int, n_labels: int, n_vehicle: int, attrs: dict[str, Any],
                 actors: ActorTable | None = None, frames: bool = True, trim_frames: bool = False):
        self.path = Path(path)
        if actors is not None and (problems := actor_table_problems(actors.ids, actors.kind, actors.size_m)):
            raise FormatError(f"{self.path}: " + "; ".join(problems))
        self._tmp = partial_path(self.path)
        self._arrays: dict[str, _BufferedArray] = {}
        # Folders created for this sequence (deepest first): an aborted write leaves no empty folder.
        self._created = [p for p in self._tmp.parents if not p.exists()]
        try:
            remove_path(self._tmp)  # a killed run's
            self._tmp.parent.mkdir(parents=True, exist_ok=True)
            root = zarr.open_group(self._tmp, mode="w", zarr_format=3)
            max_depth_m = attrs.get("max_depth_m")
            root.attrs.update({**attrs, "format": RENDER_FORMAT, "frames": frames, "depth_rel_error": _depth_codecs(max_depth_m)[1]})
            root.create_group("vehicle")
            n_actors = None if actors is None else len(actors.ids)
            if actors is not None:
                root.create_group(ACTORS).attrs.update({"kinds": ACTOR_KINDS})
            for name, (dtype, shape) in render_schema(n_frames, n_labels, n_vehicle, height, width, n_actors, frames=frames).items():
                chunks = _chunks(name, shape)
                arr = root.create_array(name, shape=shape, dtype=dtype, chunks=chunks, fill_value=0, **_codecs(name, max_depth_m))
                self._arrays[name] = _BufferedArray(arr, chunks[0], self.path)
            if actors is not None:
                self._add_table(actors)
        except OSError as exc:
            self.abort()
            raise _os_error_naming(self.path, exc) from exc
        self._root = root
        self._intensity = self._arrays.get("intensity")
        self._trim_frames = trim_frames

    def __enter__(self) -> "RenderWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self.abort()
            return
        try:
            self.close()
        except BaseException:  # incomplete, or the disk filled up at the last chunks
            self.abort()
            raise

    def add_frame(self, t_us: int, intensity: np.ndarray) -> None:
        """One gray frame (H, W) uint8 at time ``t_us``; of a writer without frames, the time only."""
        self._arrays["t_us"].append(np.int64(t_us))
        if self._intensity is not None:
            self._intensity.append(intensity)

    def add_label(self, t_us: int, rgb: np.ndarray, depth_m: np.ndarray, semantic: np.ndarray) -> None:
        """One label frame: rgb (H, W, 3) uint8, z-depth (H, W) float32 metres, class ids (H, W) uint8.

        Depth is stored rounded to DEPTH_KEEPBITS mantissa bits where max_depth_m survives the rounding, else
        lossless (:func:`_depth_codecs`; the file's ``depth_rel_error`` says which).
        """
        self._arrays["label_t_us"].append(np.int64(t_us))
        self._arrays["rgb"].append(rgb)
        self._arrays["depth"].append(depth_m)
        self._arrays["semantic"].append(semantic)

    def add_vehicle(self, t_us: int, state: dict[str, Any]) -> None:
        """One vehicle state; ``state`` has every key of VEHICLE_FIELDS."""
        self._arrays["vehicle/t_us"].append(np.int64(t_us))
        for name, (dtype, _) in VEHICLE_FIELDS.items():
            self._arrays[f"vehicle/{name}"].append(np.asarray(state[name], dtype=dtype))

    def add_actors(self, poses: np.ndarray) -> None:
        """Every actor's pose (A, 4) x, y, z, yaw (world frame, metres, radians) at the time of the last :meth:`add_vehicle`."""
        poses = np.asarray(poses, dtype=np.float32)
        if not np.isfinite(poses).all():
            raise FormatError(f"{self._tmp}: {ACTORS}/pose row {self._arrays[f'{ACTORS}/pose'].filled} is not finite")
        self._arrays[f"{ACTORS}/pose"].append(poses)

    def _add_table(self, actors: ActorTable) -> None:
        table = {"id": actors.ids, "kind": actors.kind, "semantic": actors.semantic, "size_m": actors.size_m}
        for name, (dtype, _) in ACTOR_FIELDS.items():
            for row in np.asarray(table[name], dtype=dtype):
                self._arrays[f"{ACTORS}/{name}"].append(row)

    def close(self) -> None:
        """Flush, check completeness, and rename into place."""
        for buf in self._arrays.values():
            buf.flush()
        if self._trim_frames:  # the frames an adaptive render made (at least one: the converter starts on it)
            for name in ("t_us", "intensity"):
                if name in self._arrays and self._arrays["t_us"].written:
                    self._arrays[name].trim()
        for name, buf in self._arrays.items():
            if buf.written != buf.length:
                raise FormatError(f"{self._tmp}: {name} has {buf.written} of {buf.length} rows")
        _validate(self._root, self._tmp)
        remove_path(self.path)  # the sequence rendered again (--overwrite), or a file in its place
        self._tmp.rename(self.path)

    def abort(self) -> None:
        """Delete the partial output, and the folders created for it if they are empty."""
        shutil.rmtree(self._tmp, ignore_errors=True)
        for folder in self._created:
            try:
                folder.rmdir()
            except OSError:  # not empty (another sequence), or gone
                break


def open_render(path: Path) -> zarr.Group:
    """Open ``render.zarr`` read-only and check it against the schema.

    Checks the format tag (every one of READABLE_FORMATS), that ``intensity`` is there exactly
    when the file says it kept frames (:func:`has_frames`), that every array exists with its
    dtype and consistent shapes, that ``t_us`` and ``vehicle/t_us`` strictly increase, that every
    ``label_t_us`` is an entry of ``t_us``, and, where the ``actors/`` group is there, its arrays
    and table (:func:`actor_table_problems`). Pixel values and poses are not read. Raises
    FormatError naming the file and the problem.
    """
    path = Path(path)
    if not path.exists():
        raise FormatError(f"{path}: no such render.zarr (run `eventsim render` first)")
    try:
        root = open_render_group(path)
    except Exception as exc:  # zarr raises several unrelated types for a foreign or damaged store
        raise FormatError(f"{path}: not a zarr v3 group ({exc})") from exc
    _validate(root, path)
    return root


def open_render_group(path: Path) -> zarr.Group:
    """``path`` as a read-only zarr group, unchecked (for readers that report every problem rather than stop).

    Raises whatever zarr raises for a foreign or damaged store (several unrelated types).
    """
    return zarr.open_group(path, mode="r", zarr_format=3)


def _get(root: zarr.Group, path: Path, name: str) -> zarr.Array:
    try:
        arr = root[name]
    except KeyError:
        raise FormatError(f"{path}: array {name!r} is missing") from None
    except Exception as exc:
        raise FormatError(f"{path}: array {name!r} cannot be read ({exc})") from exc
    if not isinstance(arr, zarr.Array):
        raise FormatError(f"{path}: {name!r} is not an array")
    return arr


def _check(arr: zarr.Array, path: Path, name: str, dtype: Any, shape: tuple[int, ...]) -> None:
    if arr.dtype != np.dtype(dtype):
        raise FormatError(f"{path}: {name} has dtype {arr.dtype}, expected {np.dtype(dtype)}")
    if tuple(arr.shape) != shape:
        raise FormatError(f"{path}: {name} has shape {tuple(arr.shape)}, expected {shape}")


@dataclass(frozen=True)
class ActorTracks:
    """The ``actors/`` group of a render.zarr: the table, and the poses read on demand.

    ``pose[k]`` is every actor's (x, y, z, yaw) at ``vehicle/t_us[k]``, in the order of ``ids``.
    """

    ids: np.ndarray  # (A,) int32
    kind: np.ndarray  # (A,) uint8, ACTOR_KINDS
    semantic: np.ndarray  # (A,) uint8 class ids, as in the root's ``classes`` attribute
    size_m: np.ndarray  # (A, 3) float32 length, width, height
    pose: zarr.Array  # (M, A, 4) float32
    kinds: dict[int, str]  # kind value -> name, the group's ``kinds`` attribute


def open_actors(root: zarr.Group) -> ActorTracks | None:
    """The actor tracks of a render opened by :func:`open_render`; None where the file has none.

    Files of format ``eventsim-render/1`` never have them, and a writer given no actor table
    writes none: the rest of such a file reads as usual.
    """
    if ACTORS not in root:
        return None
    table = {name: root[f"{ACTORS}/{name}"][:] for name in ACTOR_FIELDS}
    kinds = {int(k): str(v) for k, v in root[ACTORS].attrs.get("kinds", {}).items()}
    return ActorTracks(ids=table["id"], kind=table["kind"], semantic=table["semantic"], size_m=table["size_m"],
                       pose=root[f"{ACTORS}/pose"], kinds=kinds)


def _validate(root: zarr.Group, path: Path) -> None:
    fmt = root.attrs.get("format")
    if fmt not in READABLE_FORMATS:
        raise FormatError(f"{path}: format attribute is {fmt!r}, expected one of {', '.join(map(repr, READABLE_FORMATS))} "
                          "(not an eventsim render)")
    frames = _frames_attr(root, path, fmt)
    if not frames and "intensity" in root:
        raise FormatError(f"{path}: has an intensity array but its frames attribute says the frames were not kept")
    t_frames, rgb = _get(root, path, "t_us"), _get(root, path, "rgb")
    if rgb.ndim != 4:
        raise FormatError(f"{path}: rgb must be (N, H, W, 3), has shape {tuple(rgb.shape)}")
    n_frames = t_frames.shape[0] if t_frames.ndim == 1 else -1
    height, width = rgb.shape[1:3]
    label_t = _get(root, path, "label_t_us")
    vt = _get(root, path, "vehicle/t_us")
    n_labels = label_t.shape[0] if label_t.ndim == 1 else -1
    n_vehicle = vt.shape[0] if vt.ndim == 1 else -1
    n_actors = None
    if ACTORS in root:
        ids = _get(root, path, f"{ACTORS}/id")
        n_actors = ids.shape[0] if ids.ndim == 1 else -1
    for name, (dtype, shape) in render_schema(n_frames, n_labels, n_vehicle, height, width, n_actors, frames=frames).items():
        _check(_get(root, path, name), path, name, dtype, shape)
    if n_actors is not None:
        problems = actor_table_problems(ids[:], root[f"{ACTORS}/kind"][:], root[f"{ACTORS}/size_m"][:])
        if problems:
            raise FormatError(f"{path}: {problems[0]}")
    t = t_frames[:]
    check_strictly_increasing(t, path, "t_us")
    check_strictly_increasing(vt[:], path, "vehicle/t_us")
    lt = label_t[:]
    check_strictly_increasing(lt, path, "label_t_us")
    missing = ~np.isin(lt, t)
    if missing.any():
        raise FormatError(f"{path}: label_t_us {int(lt[missing][0])} is not a frame time in t_us")


def _frames_attr(root: zarr.Group, path: Path, fmt: str) -> bool:
    """The ``frames`` attribute of a format 3 or 4 file (true or false); older formats always kept the frames."""
    if fmt not in _FRAMES_FORMATS:
        return True
    frames = root.attrs.get("frames")
    if not isinstance(frames, bool):
        raise FormatError(f"{path}: frames attribute is {frames!r}, expected true or false (whether intensity was kept)")
    return frames
