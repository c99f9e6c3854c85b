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

__all__ = [
    "RENDER_FORMAT",
    "RENDER_NAME",
    "VEHICLE_FIELDS",
    "RenderWriter",
    "open_render",
    "partial_path",
]

RENDER_FORMAT = "eventsim-render/1"
RENDER_NAME = "render.zarr"

# name -> (dtype, trailing shape after the time axis; "HW" stands for the image size)
_FRAME_ARRAYS = {
    "intensity": (np.uint8, "HW"),
}
_LABEL_ARRAYS = {
    "rgb": (np.uint8, "HW3"),
    "depth": (np.float32, "HW"),
    "semantic": (np.uint8, "HW"),
}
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


def partial_path(path: Path) -> Path:
    """Where a sequence is written before it is complete."""
    path = Path(path)
    return path.with_name(path.name + ".partial")


def _trailing(spec: Any, height: int, width: int) -> tuple[int, ...]:
    if spec == "HW":
        return (height, width)
    if spec == "HW3":
        return (height, width, 3)
    return tuple(spec)


class _BufferedArray:
    """Appends rows to a zarr array of known final length, one whole chunk at a time."""

    def __init__(self, array: zarr.Array, chunk: int):
        self.array = array
        self.chunk = chunk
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
            self.array[self.written : self.written + n] = np.stack(self.rows)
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
        if self._tmp.exists():
            shutil.rmtree(self._tmp)
        self._tmp.parent.mkdir(parents=True, exist_ok=True)
        root = zarr.open_group(self._tmp, mode="w", zarr_format=3)
        root.attrs.update({**attrs, "format": RENDER_FORMAT})
        self._root = root
        self._arrays: dict[str, _BufferedArray] = {}

        def add(name: str, n: int, dtype: Any, trailing: tuple[int, ...], chunk: int) -> None:
            arr = root.create_array(
                name, shape=(n, *trailing), dtype=dtype, chunks=(chunk, *trailing), compressors=_COMPRESSORS, fill_value=0
            )
            self._arrays[name] = _BufferedArray(arr, chunk)

        for name, (dtype, spec) in _FRAME_ARRAYS.items():
            add(name, n_frames, dtype, _trailing(spec, height, width), _FRAMES_PER_CHUNK)
        add("t_us", n_frames, np.int64, (), _VEHICLE_PER_CHUNK)
        for name, (dtype, spec) in _LABEL_ARRAYS.items():
            add(name, n_labels, dtype, _trailing(spec, height, width), _LABELS_PER_CHUNK)
        add("label_t_us", n_labels, np.int64, (), _VEHICLE_PER_CHUNK)
        root.create_group("vehicle")
        add("vehicle/t_us", n_vehicle, np.int64, (), _VEHICLE_PER_CHUNK)
        for name, (dtype, trailing) in VEHICLE_FIELDS.items():
            add(f"vehicle/{name}", n_vehicle, dtype, trailing, _VEHICLE_PER_CHUNK)

    def __enter__(self) -> "RenderWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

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
        if self.path.exists():
            shutil.rmtree(self.path)
        self._tmp.rename(self.path)

    def abort(self) -> None:
        """Delete the partial output."""
        shutil.rmtree(self._tmp, ignore_errors=True)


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
        root = zarr.open_group(path, mode="r", zarr_format=3)
    except Exception as exc:  # zarr raises several unrelated types for a foreign or damaged store
        raise FormatError(f"{path}: not a zarr v3 group ({exc})") from exc
    _validate(root, path)
    return root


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


def _strictly_increasing(t: np.ndarray, path: Path, name: str) -> None:
    if t.size > 1 and not np.all(np.diff(t) > 0):
        bad = int(np.argmin(np.diff(t) > 0))
        raise FormatError(f"{path}: {name} is not strictly increasing (index {bad + 1}: {t[bad]} -> {t[bad + 1]})")


def _validate(root: zarr.Group, path: Path) -> None:
    fmt = root.attrs.get("format")
    if fmt != RENDER_FORMAT:
        raise FormatError(f"{path}: format attribute is {fmt!r}, expected {RENDER_FORMAT!r} (not an eventsim render)")
    intensity = _get(root, path, "intensity")
    if intensity.ndim != 3:
        raise FormatError(f"{path}: intensity must be (T, H, W), has shape {tuple(intensity.shape)}")
    n_frames, height, width = intensity.shape
    _check(intensity, path, "intensity", np.uint8, (n_frames, height, width))
    t_us = _get(root, path, "t_us")
    _check(t_us, path, "t_us", np.int64, (n_frames,))
    label_t = _get(root, path, "label_t_us")
    n_labels = label_t.shape[0] if label_t.ndim == 1 else -1
    _check(label_t, path, "label_t_us", np.int64, (n_labels,))
    for name, (dtype, spec) in _LABEL_ARRAYS.items():
        _check(_get(root, path, name), path, name, dtype, (n_labels, *_trailing(spec, height, width)))
    vt = _get(root, path, "vehicle/t_us")
    n_vehicle = vt.shape[0] if vt.ndim == 1 else -1
    _check(vt, path, "vehicle/t_us", np.int64, (n_vehicle,))
    for name, (dtype, trailing) in VEHICLE_FIELDS.items():
        _check(_get(root, path, f"vehicle/{name}"), path, f"vehicle/{name}", dtype, (n_vehicle, *trailing))

    t = t_us[:]
    _strictly_increasing(t, path, "t_us")
    _strictly_increasing(vt[:], path, "vehicle/t_us")
    lt = label_t[:]
    _strictly_increasing(lt, path, "label_t_us")
    missing = ~np.isin(lt, t)
    if missing.any():
        raise FormatError(f"{path}: label_t_us {int(lt[missing][0])} is not a frame time in t_us")
