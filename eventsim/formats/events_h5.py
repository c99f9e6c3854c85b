"""``events.h5``: the events of one sequence in DSEC's layout (docs/FORMAT.md).

This module is the only place that knows the layout::

    /events/x   (N,) uint16   column
    /events/y   (N,) uint16   row
    /events/t   (N,) uint32   microseconds relative to t_offset, non-decreasing
    /events/p   (N,) uint8    1 = brighter, 0 = darker
    /ms_to_idx  (M,) uint64   index of the first event with t >= 1000 * k
    /t_offset   ()   int64    added to events/t gives the render clock

Datasets are chunked and compressed with Blosc/zstd (HDF5 filter 32001) through hdf5plugin, as
DSEC's files are, so DSEC's ``EventSlicer`` reads ours unchanged (the shuffle differs per dataset:
``_COMPRESSION``). :class:`EventsWriter` streams:
it appends blocks, builds ``ms_to_idx`` as it goes, writes under ``events.h5.partial`` and renames
on a successful close.
"""

import ctypes
import errno
import logging
import os
from pathlib import Path
from typing import Any

import h5py
import hdf5plugin
import numpy as np

from eventsim.errors import FormatError

__all__ = [
    "EVENTS_FORMAT",
    "EVENTS_NAME",
    "EVENT_FIELDS",
    "EVENTS_SCHEMA",
    "EventsWriter",
    "EventsReader",
    "write_events",
    "read_events",
    "open_events_file",
    "format_tag",
    "partial_path",
]

log = logging.getLogger(__name__)

EVENTS_FORMAT = "eventsim-events/1"
EVENTS_NAME = "events.h5"
# The layout above as data: the per-event datasets under /events, then every dataset of the file,
# each with its dtype. The writer creates them; the reader and ``eventsim validate`` check them.
EVENT_FIELDS = {"x": np.uint16, "y": np.uint16, "t": np.uint32, "p": np.uint8}
EVENTS_SCHEMA = {**{f"events/{name}": dtype for name, dtype in EVENT_FIELDS.items()}, "ms_to_idx": np.uint64, "t_offset": np.int64}
# 2^18 events per HDF5 chunk: a millisecond-scale window decompresses one or two chunks, and
# the per-chunk overhead stays well under 1 % of the write time.
_CHUNK_EVENTS = 1 << 18
# Blosc with zstd level 1 (HDF5 filter 32001, DSEC's), each dataset with the shuffle that measured
# smallest (perf/bench_storage.py, docs/FORMAT.md "Storage"): the bit shuffle for x (9 of 16 bits
# used at 512 wide), t (the high bits of neighbouring times agree) and p (1 bit of 8), the byte
# shuffle for y. 3-11% smaller than the byte shuffle everywhere (the codec until issue 23; 9% over
# eight sequences) at the same cost. Not a higher level: zstd above level 1 writes different bytes with different zstd
# versions, and which one runs depends on the process: Mesa's GL loads the system libzstd, whose
# symbols then take the place of hdf5plugin's own copy, so `eventsim render --events` (GL) and
# `eventsim convert` (no GL) would no longer write the same file. Files written with the earlier
# codec read unchanged: HDF5 records each dataset's filters.
_BLOSC = {shuffle: hdf5plugin.Blosc(cname="zstd", clevel=1, shuffle=shuffle) for shuffle in (hdf5plugin.Blosc.SHUFFLE, hdf5plugin.Blosc.BITSHUFFLE)}
_COMPRESSION = {
    "x": _BLOSC[hdf5plugin.Blosc.BITSHUFFLE],
    "y": _BLOSC[hdf5plugin.Blosc.SHUFFLE],
    "t": _BLOSC[hdf5plugin.Blosc.BITSHUFFLE],
    "p": _BLOSC[hdf5plugin.Blosc.BITSHUFFLE],
    "ms_to_idx": _BLOSC[hdf5plugin.Blosc.SHUFFLE],
}
_MAX_T_REL = np.iinfo(np.uint32).max
# Disk space claimed before each write (_DiskClaim), on top of the file's size and the data of the
# write: data handed to HDF5 earlier but still in its chunk caches (1 MiB for each of the 4
# datasets, written out later), and metadata not yet placed in the file and Blosc's chunk headers.
_CACHED_BOUND = 4 << 20
_META_MARGIN = 256 << 10
_BYTES_PER_EVENT = sum(np.dtype(dtype).itemsize for dtype in EVENT_FIELDS.values())
_FALLOC_FL_KEEP_SIZE = 1
# fallocate(2) answers these where a file system cannot reserve space: writes then go unreserved.
_NO_RESERVING = {errno.EOPNOTSUPP, errno.ENOSYS, errno.ENODEV}


def partial_path(path: Path) -> Path:
    """Where ``events.h5`` is written before it is complete."""
    path = Path(path)
    return path.with_name(path.name + ".partial")


def _libc_fallocate() -> Any:
    """libc's ``fallocate(fd, mode, offset, len)``, or None where there is none (not Linux)."""
    try:
        fn = ctypes.CDLL(None, use_errno=True).fallocate
    except (OSError, AttributeError):
        return None
    fn.argtypes = (ctypes.c_int, ctypes.c_int, ctypes.c_int64, ctypes.c_int64)
    fn.restype = ctypes.c_int
    return fn


_FALLOCATE = _libc_fallocate()


class _DiskClaim:
    """Disk blocks claimed for a file ahead of HDF5's writes into it, so that a full disk never fails inside HDF5.

    HDF5 (2.0) does not survive a failed write: closing a dataset whose flush failed frees it
    half-way, and the file's final close (a second ``close()``, or the interpreter's exit) flushes
    it again and segfaults (H5D__flush_all_cb). That was ``eventsim convert`` on a full disk: exit
    139, two h5py tracebacks, a ``.partial`` left. So before each write the writer claims the space
    the write can take, with fallocate(2) and FALLOC_FL_KEEP_SIZE (blocks claimed, the file's size
    and so its bytes unchanged); a full disk fails here, before HDF5 sees the data, and the partial
    file is then closed normally and deleted. On a file system that cannot claim space, writes go
    ahead unclaimed.
    """

    def __init__(self, path: Path):
        self._fd = os.open(path, os.O_WRONLY)
        self._end = 0  # bytes [0, end) are claimed
        self._enabled = _FALLOCATE is not None

    def claim(self, end: int) -> None:
        """Claim the blocks of bytes [0, end); raise OSError ENOSPC where the disk has not that much room."""
        if not self._enabled or end <= self._end:
            return
        if _FALLOCATE(self._fd, _FALLOC_FL_KEEP_SIZE, self._end, end - self._end) != 0:
            code = ctypes.get_errno()
            if code in _NO_RESERVING:
                self._enabled = False
                return
            raise OSError(code, os.strerror(code))
        self._end = end

    def release(self) -> None:
        """Give back the blocks claimed past the end of the file, and close it (idempotent)."""
        if self._fd < 0:
            return
        try:
            os.ftruncate(self._fd, os.fstat(self._fd).st_size)  # frees what lies past the end
        finally:
            os.close(self._fd)
            self._fd = -1


def open_events_file(path: Path) -> h5py.File:
    """``path`` as a read-only HDF5 file, unchecked, with the Blosc filter registered (for readers that report every problem)."""
    return h5py.File(path, "r")


def format_tag(file: h5py.File) -> Any:
    """The ``format`` root attribute of an open file, as str when it is text (h5py may return bytes)."""
    fmt = file.attrs.get("format")
    return fmt.decode() if isinstance(fmt, bytes) else fmt


def _attr_value(name: str, value: Any) -> Any:
    if isinstance(value, (bool, int, float, str, np.integer, np.floating, np.bool_)):
        return value
    raise TypeError(f"attribute {name!r}: {type(value).__name__} is not a scalar or str (encode it as JSON text)")


class EventsWriter:
    """Streams events into ``events.h5``; use as a context manager.

    Args:
        path: the final ``.../events.h5``.
        width, height: sensor size in pixels.
        t_offset_us: render-clock time stored as ``t_offset``; appended times must be >= it and
            less than it + 2^32 us (71.6 min).
        attrs: root attributes (scalars or str); ``format``, ``width``, ``height`` are added here.
        t_end_us: render-clock end of the recording; ``ms_to_idx`` covers every millisecond up to
            it even when the last events come earlier. Defaults to the last event's time.

    Appended blocks must be in time order, also across blocks. Leaving the ``with`` block through
    an exception deletes the partial file, so a reader never sees half a sequence.
    """

    def __init__(self, path: Path, *, width: int, height: int, t_offset_us: int, attrs: dict[str, Any], t_end_us: int | None = None):
        self.path = Path(path)
        self._tmp = partial_path(self.path)
        self.width = int(width)
        self.height = int(height)
        self.t_offset_us = int(t_offset_us)
        self._t_end_us = t_end_us
        self._n = 0
        self._last_t = -1  # relative to t_offset
        self._ms: list[np.ndarray] = [np.zeros(0, np.uint64)]
        self._n_ms = 0  # entries of ms_to_idx already determined
        # One HDF5 chunk of each dataset, in the file's dtypes: appended events are converted once,
        # into here, and handed to HDF5 a whole chunk at a time.
        self._staged = {name: np.empty(_CHUNK_EVENTS, dtype) for name, dtype in EVENT_FIELDS.items()}
        self._n_staged = 0
        self._file: h5py.File | None = None
        self._claim: _DiskClaim | None = None
        self._owns_tmp = False  # whether the partial file is this writer's to delete
        self._handed = 0  # bytes of data handed to HDF5
        try:
            self._tmp.parent.mkdir(parents=True, exist_ok=True)
            self._tmp.unlink(missing_ok=True)  # a killed run's
            self._owns_tmp = True
            self._file = f = h5py.File(self._tmp, "w")
            self._claim = _DiskClaim(self._tmp)
            self._claim.claim(_META_MARGIN)
            f.attrs["format"] = EVENTS_FORMAT
            f.attrs["width"] = self.width
            f.attrs["height"] = self.height
            for name, value in attrs.items():
                f.attrs[name] = _attr_value(name, value)
            group = f.create_group("events")
            self._dsets = {
                name: group.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype, chunks=(_CHUNK_EVENTS,), **_COMPRESSION[name])
                for name, dtype in EVENT_FIELDS.items()
            }
            f.create_dataset("t_offset", data=np.int64(self.t_offset_us))
        except OSError as exc:
            self.abort()
            raise self._os_error(exc) from exc
        except BaseException:
            self.abort()
            raise

    def _os_error(self, exc: OSError) -> OSError:
        """``exc`` naming this file: h5py's name none, or the ``.partial`` that is deleted."""
        return OSError(exc.errno, exc.strerror or str(exc), str(self.path))

    def _claim_for(self, n_bytes: int) -> None:
        """Claim the disk space that handing ``n_bytes`` more to HDF5 can take (see :class:`_DiskClaim`)."""
        cached = min(self._handed, _CACHED_BOUND)
        try:
            self._claim.claim(self._file.id.get_filesize() + cached + n_bytes + _META_MARGIN)
        except OSError as exc:
            raise self._os_error(exc) from exc
        self._handed += n_bytes

    def __enter__(self) -> "EventsWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def __len__(self) -> int:
        return self._n

    def append(self, x: np.ndarray, y: np.ndarray, t_us: np.ndarray, p: np.ndarray) -> None:
        """Append N events: x, y (N,) < width/height, t_us (N,) int64 render clock, p (N,) in {0, 1}."""
        if self._file is None:
            raise ValueError(f"{self.path}: writer is closed")
        t_us = np.asarray(t_us)
        n = t_us.shape[0] if t_us.ndim == 1 else -1
        arrays = {"x": np.asarray(x), "y": np.asarray(y), "p": np.asarray(p)}
        for name, a in arrays.items():
            if a.shape != (n,):
                raise ValueError(f"{self.path}: {name} has shape {a.shape}, t_us has shape {t_us.shape}")
        if n == 0:
            return
        if not np.issubdtype(t_us.dtype, np.integer):
            raise ValueError(f"{self.path}: t_us must be integer microseconds, got dtype {t_us.dtype}")
        first, last = int(t_us[0]) - self.t_offset_us, int(t_us[-1]) - self.t_offset_us
        if first < self._last_t or (n > 1 and np.any(t_us[1:] < t_us[:-1])):
            raise ValueError(f"{self.path}: events out of time order (t must be non-decreasing across appends)")
        if first < 0 or last > _MAX_T_REL:
            raise ValueError(f"{self.path}: t_us {int(t_us[0])}..{int(t_us[-1])} outside t_offset {self.t_offset_us} + [0, 2^32) us")
        if int(arrays["x"].max()) >= self.width or int(arrays["y"].max()) >= self.height:
            raise ValueError(f"{self.path}: x/y outside the {self.width}x{self.height} sensor")
        if int(arrays["p"].max()) > 1:
            raise ValueError(f"{self.path}: polarity must be 0 or 1")
        self._extend_ms(t_us, self._n, last)
        arrays["t"] = t_us
        done = 0
        while done < n:
            a = self._n_staged
            k = min(n - done, _CHUNK_EVENTS - a)
            for name, data in arrays.items():
                if name == "t":  # relative to t_offset, into uint32: checked in range above
                    np.subtract(data[done : done + k], self.t_offset_us, out=self._staged["t"][a : a + k], casting="unsafe")
                else:
                    self._staged[name][a : a + k] = data[done : done + k]
            self._n_staged = a + k
            done += k
            if self._n_staged == _CHUNK_EVENTS:
                self._flush()
        self._n += n
        self._last_t = last

    def _flush(self) -> None:
        # Whole HDF5 chunks until the last: a partly filled compressed chunk would be decompressed
        # and recompressed by every later write into it.
        n = self._n_staged
        if n == 0:
            return
        self._claim_for(n * _BYTES_PER_EVENT)
        start = self._dsets["t"].shape[0]
        for name, data in self._staged.items():
            d = self._dsets[name]
            d.resize((start + n,))
            d[start:] = data[:n]
        self._n_staged = 0

    def _extend_ms(self, t_us: np.ndarray, start: int, up_to_us: int) -> None:
        # Entry k is final once an event with t >= 1000 k has been seen: later events come later.
        k_hi = up_to_us // 1000
        if k_hi < self._n_ms:
            return
        ks = np.arange(self._n_ms, k_hi + 1, dtype=np.int64)
        self._ms.append((start + np.searchsorted(t_us, ks * 1000 + self.t_offset_us, side="left")).astype(np.uint64))
        self._n_ms = k_hi + 1

    def close(self, attrs: dict[str, Any] | None = None) -> None:
        """Write the last events, ``attrs`` (root attributes known only at the end) and ``ms_to_idx``; close, and rename into place."""
        if self._file is None:
            return
        try:
            self._flush()
            for name, value in (attrs or {}).items():
                self._file.attrs[name] = _attr_value(name, value)
            end = self._last_t if self._t_end_us is None else max(self._last_t, int(self._t_end_us) - self.t_offset_us)
            if end >= 0 and end // 1000 >= self._n_ms:
                # Milliseconds after the last event: their first event with t >= 1000 k is "none yet", N.
                self._ms.append(np.full(end // 1000 + 1 - self._n_ms, self._n, np.uint64))
                self._n_ms = end // 1000 + 1
            ms = np.concatenate(self._ms) if self._n_ms else np.zeros(1, np.uint64)
            self._claim_for(ms.nbytes)
            self._file.create_dataset("ms_to_idx", data=ms, chunks=(min(len(ms), 1 << 16),), **_COMPRESSION["ms_to_idx"])
            file, self._file = self._file, None  # closed at most once, whatever happens
            file.close()
            self._claim.release()
            os.replace(self._tmp, self.path)
        except BaseException:
            self.abort()
            raise
        log.debug("%s: %d events", self.path, self._n)

    def abort(self) -> None:
        """Close and delete the partial file (idempotent)."""
        file, self._file = self._file, None
        try:
            if file is not None:
                file.close()
        except Exception as exc:  # only where no space could be claimed; a second close() would crash HDF5
            log.debug("%s: closing the partial file failed (%s)", self._tmp, exc)
        finally:
            if self._claim is not None:
                self._claim.release()
            if self._owns_tmp:
                self._tmp.unlink(missing_ok=True)


def write_events(path: Path, events: dict[str, np.ndarray], *, width: int, height: int, attrs: dict[str, Any], t_offset_us: int = 0) -> None:
    """Write a whole in-memory event set (dict x, y, t (int64 us, render clock), p) in one go."""
    with EventsWriter(path, width=width, height=height, t_offset_us=t_offset_us, attrs=attrs) as w:
        w.append(events["x"], events["y"], events["t"], events["p"])


class EventsReader:
    """Read-only access to ``events.h5`` by time window, without loading the file.

    ``slice(t0, t1)`` returns the events with t0 <= t < t1 (render clock, us), found through
    ``ms_to_idx`` and a binary search inside the two boundary milliseconds only. Invariants relied
    on: ``t[ms_to_idx[k]] >= 1000 k`` and ``t[ms_to_idx[k] - 1] < 1000 k`` (t relative to t_offset).
    """

    def __init__(self, path: Path):
        self.path = Path(path)
        if not self.path.is_file():
            raise FormatError(f"{self.path}: no such events.h5 (run `eventsim convert` first)")
        try:
            self._file = open_events_file(self.path)
        except OSError as exc:
            raise FormatError(f"{self.path}: not a readable HDF5 file ({exc}); it may be truncated or foreign") from exc
        try:
            self._open()
        except BaseException:
            self._file.close()
            raise

    def _open(self) -> None:
        f = self._file
        fmt = format_tag(f)
        if fmt != EVENTS_FORMAT:
            raise FormatError(f"{self.path}: format attribute is {fmt!r}, expected {EVENTS_FORMAT!r} (not an eventsim events file)")
        for name, dtype in EVENT_FIELDS.items():
            d = f.get(f"events/{name}")
            if not isinstance(d, h5py.Dataset) or d.dtype != dtype or d.ndim != 1:
                raise FormatError(f"{self.path}: events/{name} is missing or not a 1-D {np.dtype(dtype)} dataset")
        n = f["events/t"].shape[0]
        if any(f[f"events/{k}"].shape[0] != n for k in EVENT_FIELDS):
            raise FormatError(f"{self.path}: events/x, y, t, p differ in length")
        if "ms_to_idx" not in f or "t_offset" not in f:
            raise FormatError(f"{self.path}: ms_to_idx or t_offset is missing")
        self._t = f["events/t"]
        self._n = n
        self._ms = f["ms_to_idx"][:].astype(np.int64)
        self.t_offset_us = int(f["t_offset"][()])
        self.width = int(f.attrs["width"])
        self.height = int(f.attrs["height"])
        self.attrs = {k: (v.decode() if isinstance(v, bytes) else v.item() if isinstance(v, np.generic) else v) for k, v in f.attrs.items()}
        if n:
            try:
                first, last = int(self._t[0]), int(self._t[n - 1])
            except OSError as exc:
                raise FormatError(f"{self.path}: events cannot be decompressed ({exc}); is hdf5plugin installed?") from exc
            self.t_range_us = (first + self.t_offset_us, last + self.t_offset_us + 1)
        else:
            self.t_range_us = (self.t_offset_us, self.t_offset_us)

    def __enter__(self) -> "EventsReader":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        self._file.close()

    def __len__(self) -> int:
        return self._n

    def _index(self, t_rel: int) -> int:
        """Index of the first event with t >= t_rel (relative us)."""
        if t_rel <= 0:
            return 0
        k = t_rel // 1000
        if k + 1 >= len(self._ms):
            lo = int(self._ms[-1]) if len(self._ms) else 0
            hi = self._n
        else:
            lo, hi = int(self._ms[k]), int(self._ms[k + 1])
        if lo >= hi:
            return lo
        return lo + int(np.searchsorted(self._t[lo:hi], t_rel, side="left"))

    def slice(self, t_start_us: int | None = None, t_end_us: int | None = None) -> dict[str, np.ndarray]:
        """Events with t_start_us <= t < t_end_us (render clock; None = open end).

        Returns dict x, y (uint16), t (int64 us, render clock), p (uint8).
        """
        i0 = 0 if t_start_us is None else self._index(int(t_start_us) - self.t_offset_us)
        i1 = self._n if t_end_us is None else self._index(int(t_end_us) - self.t_offset_us)
        i1 = max(i0, i1)
        ev = self._file["events"]
        try:
            out = {k: ev[k][i0:i1] for k in ("x", "y", "t", "p")}
        except OSError as exc:
            raise FormatError(f"{self.path}: events cannot be read ({exc}); truncated file, or hdf5plugin missing") from exc
        out["t"] = out["t"].astype(np.int64) + self.t_offset_us
        return out


def read_events(path: Path, t_start_us: int | None = None, t_end_us: int | None = None) -> dict[str, np.ndarray]:
    """Events of ``path`` with t_start_us <= t < t_end_us (render clock, us), as dict x, y, t, p."""
    with EventsReader(path) as r:
        return r.slice(t_start_us, t_end_us)
