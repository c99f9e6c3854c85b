"""``render.zarr``: the frames, labels and vehicle state of one sequence (docs/FORMAT.md).

This module is the only place that knows the layout: :class:`RenderWriter` writes it,
:func:`open_render` reads and validates it. A sequence is written into ``render.zarr.partial``
and renamed to ``render.zarr`` only once every array is complete, so a reader (or a resumed
run) never sees half a sequence.
"""

import shutil
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from zarr.codecs import BloscCodec, BloscShuffle

from eventsim.errors import FormatError
from eventsim.formats.checks import check_strictly_increasing

__all__ = [
    "RENDER_FORMAT",
    "RENDER_NAME",
    "VEHICLE_FIELDS",
    "render_schema",
    "invalid_depth",
    "RenderWriter",
    "open_render",
    "open_render_group",
    "partial_path",
    "remove_path",
]

RENDER_FORMAT = "eventsim-render/1"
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
# Frames per chunk: one chunk of intensity is 50 x 512 x 256 = 6.5 MB before compression, a
# tenth of a second at 500 Hz, which keeps the writer's buffer and a reader's window small.
_FRAMES_PER_CHUNK = 50
_LABELS_PER_CHUNK = 5
_VEHICLE_PER_CHUNK = 10_000
# zstd level 1 inside Blosc with byte shuffle: about as fast as writing raw, several times smaller.
_COMPRESSORS = (BloscCodec(cname="zstd", clevel=1, shuffle=BloscShuffle.shuffle),)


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


def render_schema(n_frames: int, n_labels: int, n_vehicle: int, height: int, width: int) -> dict[str, tuple[Any, tuple[int, ...]]]:
    """Every array of render.zarr: name -> (dtype, shape), in writing order (docs/FORMAT.md).

    The one definition of the layout: the writer creates these arrays, :func:`open_render` and
    ``eventsim validate`` check against them.
    """
    schema: dict[str, tuple[Any, tuple[int, ...]]] = {
        "intensity": (np.uint8, (n_frames, height, width)),
        "t_us": (np.int64, (n_frames,)),
        "rgb": (np.uint8, (n_labels, height, width, 3)),
        "depth": (np.float32, (n_labels, height, width)),
        "semantic": (np.uint8, (n_labels, height, width)),
        "label_t_us": (np.int64, (n_labels,)),
        "vehicle/t_us": (np.int64, (n_vehicle,)),
    }
    for name, (dtype, trailing) in VEHICLE_FIELDS.items():
        schema[f"vehicle/{name}"] = (dtype, (n_vehicle, *trailing))
    return schema


def _rows_per_chunk(name: str, shape: tuple[int, ...]) -> int:
    if len(shape) < 3:
        return _VEHICLE_PER_CHUNK
    return _FRAMES_PER_CHUNK if name == "intensity" else _LABELS_PER_CHUNK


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

    def append(self, row: np.ndarray) -> None:
        row = np.asarray(row)
        if row.dtype != self.array.dtype or row.shape != self.array.shape[1:]:
            raise FormatError(
                f"{self.array.path}: row of dtype {row.dtype} and shape {row.shape} does not match "
                f"{self.array.dtype} {self.array.shape[1:]}"
            )
        if self.written + len(self.rows) >= self.array.shape[0]:
            raise FormatError(f"{self.array.path}: more rows than the {self.array.shape[0]} declared")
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


class RenderWriter:
    """Writes one sequence's ``render.zarr``; use as a context manager.

    The lengths of the three clocks are declared up front (a sequence's duration and rates fix
    them), rows are appended in time order, and :meth:`close` checks that every array is full
    and timestamps strictly increase, then renames the partial folder into place. Leaving the
    ``with`` block through an exception deletes the partial folder.

    Args:
        path: the final ``.../render.zarr``.
        height, width: image size in pixels.
        n_frames: intensity frames (render rate x duration).
        n_labels: rgb/depth/semantic frames (label rate x duration).
        n_vehicle: vehicle states (physics rate x duration).
        attrs: group attributes (town, seed, rates, camera, config...); ``format`` is added here.
    """

    def __init__(self, path: Path, *, height: int, width: int, n_frames: int, n_labels: int, n_vehicle: int, attrs: dict[str, Any]):
        self.path = Path(path)
        self._tmp = partial_path(self.path)
        self._arrays: dict[str, _BufferedArray] = {}
        # Folders created for this sequence (deepest first): an aborted write leaves no empty folder.
        self._created = [p for p in self._tmp.parents if not p.exists()]
        try:
            remove_path(self._tmp)  # a killed run's
            self._tmp.parent.mkdir(parents=True, exist_ok=True)
            root = zarr.open_group(self._tmp, mode="w", zarr_format=3)
            root.attrs.update({**attrs, "format": RENDER_FORMAT})
            root.create_group("vehicle")
            for name, (dtype, shape) in render_schema(n_frames, n_labels, n_vehicle, height, width).items():
                chunk = _rows_per_chunk(name, shape)
                arr = root.create_array(name, shape=shape, dtype=dtype, chunks=(chunk, *shape[1:]), compressors=_COMPRESSORS,
                                        fill_value=0)
                self._arrays[name] = _BufferedArray(arr, chunk, self.path)
        except OSError as exc:
            self.abort()
            raise _os_error_naming(self.path, exc) from exc
        self._root = root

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
        """One gray frame (H, W) uint8 at time ``t_us``."""
        self._arrays["t_us"].append(np.int64(t_us))
        self._arrays["intensity"].append(intensity)

    def add_label(self, t_us: int, rgb: np.ndarray, depth_m: np.ndarray, semantic: np.ndarray) -> None:
        """One label frame: rgb (H, W, 3) uint8, z-depth (H, W) float32 metres, class ids (H, W) uint8."""
        self._arrays["label_t_us"].append(np.int64(t_us))
        self._arrays["rgb"].append(rgb)
        self._arrays["depth"].append(depth_m)
        self._arrays["semantic"].append(semantic)

    def add_vehicle(self, t_us: int, state: dict[str, Any]) -> None:
        """One vehicle state; ``state`` has every key of VEHICLE_FIELDS."""
        self._arrays["vehicle/t_us"].append(np.int64(t_us))
        for name, (dtype, _) in VEHICLE_FIELDS.items():
            self._arrays[f"vehicle/{name}"].append(np.asarray(state[name], dtype=dtype))

    def close(self) -> None:
        """Flush, check completeness, and rename into place."""
        for buf in self._arrays.values():
            buf.flush()
        for name, buf in self._arrays.items():
            if buf.written != buf.array.shape[0]:
                raise FormatError(f"{self._tmp}: {name} has {buf.written} of {buf.array.shape[0]} rows")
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

    Checks the format tag, that every array exists with its dtype and consistent shapes, that
    ``t_us`` and ``vehicle/t_us`` strictly increase, and that every ``label_t_us`` is an entry of
    ``t_us``. Pixel values are not read. Raises FormatError naming the file and the problem.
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


def _validate(root: zarr.Group, path: Path) -> None:
    fmt = root.attrs.get("format")
    if fmt != RENDER_FORMAT:
        raise FormatError(f"{path}: format attribute is {fmt!r}, expected {RENDER_FORMAT!r} (not an eventsim render)")
    intensity = _get(root, path, "intensity")
    if intensity.ndim != 3:
        raise FormatError(f"{path}: intensity must be (T, H, W), has shape {tuple(intensity.shape)}")
    n_frames, height, width = intensity.shape
    label_t = _get(root, path, "label_t_us")
    vt = _get(root, path, "vehicle/t_us")
    n_labels = label_t.shape[0] if label_t.ndim == 1 else -1
    n_vehicle = vt.shape[0] if vt.ndim == 1 else -1
    for name, (dtype, shape) in render_schema(n_frames, n_labels, n_vehicle, height, width).items():
        _check(_get(root, path, name), path, name, dtype, shape)
    t = root["t_us"][:]
    check_strictly_increasing(t, path, "t_us")
    check_strictly_increasing(vt[:], path, "vehicle/t_us")
    lt = label_t[:]
    check_strictly_increasing(lt, path, "label_t_us")
    missing = ~np.isin(lt, t)
    if missing.any():
        raise FormatError(f"{path}: label_t_us {int(lt[missing][0])} is not a frame time in t_us")
