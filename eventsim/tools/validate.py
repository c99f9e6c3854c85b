"""``eventsim validate``: every file of a dataset against ``dataset.json`` and against its schema.

Unlike the readers, which stop at the first problem, validation collects every problem it can
find and reports each as ``path: reason``. Checks, per sequence:

* manifest: its shape (``manifest.manifest_problems``); the folder and every listed file exist,
  with the recorded size and sha256; files and folders on disk that the manifest does not list;
  leftover ``.partial`` output.
* confinement: a symbolic link inside the dataset that leads out of it is reported and not
  followed, so nothing outside the dataset folder is opened or hashed.
* ``render.zarr``: format tag; every array present with its dtype and a shape consistent with the
  others (``intensity`` only where the file kept its frames: ``has_frames``); every chunk
  decodes; ``t_us``, ``label_t_us`` and ``vehicle/t_us`` strictly increase; every label time is a
  frame time; depth finite and in (0, max_depth_m]; class ids known. Where
  the optional ``actors/`` group is there: its arrays likewise, actor ids unique, kinds and
  classes known, box sizes finite and > 0, every pose finite.
* ``events.h5``: datasets present with the DSEC dtypes and equal lengths; events sorted by time
  and inside the sensor; polarity 0/1; ``ms_to_idx[k]`` is the first event with t >= 1000 k;
  events inside the render clock; sensor size equal to the camera's. A sequence rendered without
  its frames must have one: nothing else can make its events.
"""

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from eventsim.errors import FormatError
from eventsim.formats.checks import order_violation
from eventsim.formats.events_h5 import EVENT_FIELDS, EVENTS_FORMAT, EVENTS_NAME, EVENTS_SCHEMA, format_tag, open_events_file
from eventsim.formats.manifest import MANIFEST_NAME, file_digest, load_manifest
from eventsim.formats.render_zarr import (ACTORS, READABLE_FORMATS, RENDER_NAME, actor_table_problems, has_frames, invalid_depth,
                                         open_render_group, render_schema)
from eventsim.tools.dataset import SequenceRef, find_sequences

__all__ = ["Problem", "validate_dataset", "validate_render", "validate_events"]

_BLOCK = 50  # rows (frames) read at once
_EVENT_BLOCK = 1 << 22  # events read at once


@dataclass(frozen=True)
class Problem:
    """One thing wrong: the file (or folder) and why."""

    path: Path
    reason: str

    def __str__(self) -> str:
        return f"{self.path}: {self.reason}"


class _Report:
    def __init__(self) -> None:
        self.problems: list[Problem] = []

    def add(self, path: Path, reason: str) -> None:
        self.problems.append(Problem(Path(path), reason))


def _blocks(arr: Any, block: int):
    for s in range(0, arr.shape[0], block):
        yield arr[s : s + block]


# --- render.zarr


def _increasing(rep: _Report, path: Path, name: str, t: np.ndarray, strict: bool = True) -> None:
    found = order_violation(t, strict=strict)
    if found is not None:
        what = "strictly increasing" if strict else "sorted (non-decreasing)"
        rep.add(path, f"{name} is not {what}: {found.count} violation(s), first at index {found.index} ({found.previous} -> {found.value})")


def _open_arrays(rep: _Report, path: Path) -> tuple[dict[str, Any], dict[str, Any]] | None:
    """The group's attributes and whichever of the schema's arrays open; None if the group does not."""
    import zarr

    try:
        root = open_render_group(path)
    except Exception as exc:  # zarr raises several unrelated types for a damaged store
        rep.add(path, f"not a readable zarr v3 group ({exc})")
        return None
    attrs = dict(root.attrs)
    if attrs.get("format") not in READABLE_FORMATS:
        rep.add(path, f"format attribute is {attrs.get('format')!r}, expected one of {', '.join(map(repr, READABLE_FORMATS))}")
    frames = has_frames(root)
    if not frames and "intensity" in root:
        rep.add(path, "has an intensity array but its frames attribute says the frames were not kept")
    arrays: dict[str, Any] = {}
    for name in render_schema(0, 0, 0, 0, 0, 0 if ACTORS in root else None, frames=frames):
        try:
            arr = root[name]
        except KeyError:
            rep.add(path, f"array {name!r} is missing")
            continue
        except Exception as exc:
            rep.add(path, f"array {name!r} cannot be opened ({exc})")
            continue
        if not isinstance(arr, zarr.Array):
            rep.add(path, f"{name!r} is not an array")
            continue
        arrays[name] = arr
    return attrs, arrays


def _sizes(arrays: dict[str, Any], camera: dict[str, Any]) -> dict[str, int | None]:
    """The schema's sizes T, N, M, H, W, A from whichever arrays are there (H, W from the camera without intensity).

    Every array is then checked against them, so one damaged array is reported once, not as a
    mismatch of all the others.
    """
    def length(name: str) -> int | None:
        return arrays[name].shape[0] if name in arrays else None

    intensity = arrays.get("intensity")
    if intensity is not None and intensity.ndim == 3:
        n_frames, height, width = intensity.shape
    else:
        n_frames, height, width = length("t_us"), camera.get("height"), camera.get("width")
    return {"T": n_frames, "N": length("label_t_us"), "M": length("vehicle/t_us"), "H": height, "W": width,
            "A": length(f"{ACTORS}/id")}


def _check_layout(rep: _Report, path: Path, arrays: dict[str, Any], sizes: dict[str, int | None]) -> dict[str, Any]:
    """The arrays whose dtype (and shape, where the sizes are known) match the schema."""
    good: dict[str, Any] = {}
    shapes = render_schema(*(sizes[k] for k in "TNMHW"), sizes["A"]) if None not in (sizes[k] for k in "TNMHW") else {}
    for name, (dtype, _) in render_schema(0, 0, 0, 0, 0, 0).items():
        arr = arrays.get(name)
        if arr is None:
            continue
        ok = True
        if arr.dtype != np.dtype(dtype):
            rep.add(path, f"{name} has dtype {arr.dtype}, expected {np.dtype(dtype)}")
            ok = False
        if name in shapes:
            want = shapes[name][1]
            if tuple(arr.shape) != want:
                rep.add(path, f"{name} has shape {tuple(arr.shape)}, expected {want}")
                ok = False
        if ok:
            good[name] = arr
    return good


def _check_depth(rep: _Report, path: Path, depth: Any, max_depth: float) -> None:
    for i, d in enumerate(_blocks(depth, _BLOCK)):
        bad = invalid_depth(d, max_depth)
        if bad.any():
            frame = i * _BLOCK + int(np.argmax(bad.reshape(len(d), -1).any(axis=1)))
            rep.add(path, f"depth has {int(bad.sum())} value(s) that are NaN, infinite, <= 0 or > max_depth_m {max_depth} (first in label {frame})")
            return


def _check_classes(rep: _Report, path: Path, semantic: Any, classes: set[int]) -> None:
    seen = np.zeros(256, bool)
    for s in _blocks(semantic, _BLOCK):
        seen[np.unique(s)] = True
    unknown = sorted(set(np.flatnonzero(seen).tolist()) - classes) if classes else []
    if unknown:
        rep.add(path, f"semantic has class id(s) {unknown} not in the classes attribute")


def _check_poses(rep: _Report, path: Path, pose: Any) -> None:
    """Every actor pose finite (read a chunk at a time)."""
    n_bad, first = 0, None
    for i, p in enumerate(_blocks(pose, pose.chunks[0])):
        bad = ~np.isfinite(p).all(axis=-1)
        if bad.any() and first is None:
            first = i * pose.chunks[0] + int(np.argmax(bad.any(axis=1)))
        n_bad += int(bad.sum())
    if n_bad:
        rep.add(path, f"{ACTORS}/pose has {n_bad} pose(s) with NaN or infinite values (first at vehicle step {first})")


def _check_actors(rep: _Report, path: Path, values: dict[str, np.ndarray], classes: set[int]) -> None:
    """The actor table's rules (:func:`actor_table_problems`), and its classes among the ``classes`` attribute."""
    table = [values.get(f"{ACTORS}/{name}") for name in ("id", "kind", "size_m")]
    if all(v is not None for v in table):
        for problem in actor_table_problems(*table):
            rep.add(path, problem)
    semantic = values.get(f"{ACTORS}/semantic")
    unknown = sorted(set(semantic.tolist()) - classes) if semantic is not None and classes else []
    if unknown:
        rep.add(path, f"{ACTORS}/semantic has class id(s) {unknown} not in the classes attribute")


def _read_finite(rep: _Report, path: Path, name: str, arr: Any) -> np.ndarray:
    values = arr[:]
    if values.dtype.kind == "f" and not np.all(np.isfinite(values)):
        rep.add(path, f"{name} has NaN or infinite values")
    return values


def _check_content(rep: _Report, path: Path, good: dict[str, Any], attrs: dict[str, Any]) -> dict[str, np.ndarray]:
    """Decode every chunk of the good arrays once, checking values on the way; returns the 1-D and 2-D arrays read whole."""
    values: dict[str, np.ndarray] = {}
    max_depth = float(attrs.get("max_depth_m", 1000.0))
    classes = {int(k) for k in attrs.get("classes", {})}
    for name, arr in good.items():
        try:
            if name == "depth":
                _check_depth(rep, path, arr, max_depth)
            elif name == "semantic":
                _check_classes(rep, path, arr, classes)
            elif name == f"{ACTORS}/pose":
                _check_poses(rep, path, arr)
            elif arr.ndim >= 3:
                for _ in _blocks(arr, _BLOCK):
                    pass
            else:
                values[name] = _read_finite(rep, path, name, arr)
        except Exception as exc:  # a damaged chunk: zarr/numcodecs raise codec-specific errors
            rep.add(path, f"{name} cannot be decoded ({type(exc).__name__}: {exc})")
    _check_actors(rep, path, values, classes)
    return values


def _check_clocks(rep: _Report, path: Path, values: dict[str, np.ndarray]) -> None:
    for name in ("t_us", "label_t_us", "vehicle/t_us"):
        if name in values:
            _increasing(rep, path, name, values[name])
    if "t_us" in values and "label_t_us" in values:
        t, lt = values["t_us"], values["label_t_us"]
        missing = ~np.isin(lt, t)
        if missing.any():
            rep.add(path, f"{int(missing.sum())} label time(s) are not frame times in t_us (first: label_t_us {int(lt[missing][0])})")


def validate_render(path: Path, rep: _Report | None = None) -> tuple[list[Problem], dict[str, Any] | None]:
    """Problems of one ``render.zarr``, and the facts the events check needs (None if unreadable)."""
    rep = rep if rep is not None else _Report()
    path = Path(path)
    opened = _open_arrays(rep, path)
    if opened is None:
        return rep.problems, None
    attrs, arrays = opened
    cam = attrs.get("camera", {})
    sizes = _sizes(arrays, cam)
    if cam and (cam.get("width"), cam.get("height")) != (sizes["W"], sizes["H"]):
        rep.add(path, f"camera attribute says {cam.get('width')}x{cam.get('height')} but intensity is {sizes['W']}x{sizes['H']}")
    values = _check_content(rep, path, _check_layout(rep, path, arrays, sizes), attrs)
    _check_clocks(rep, path, values)
    facts = None
    if "t_us" in values and sizes["W"] is not None:
        facts = {"t_us": values["t_us"], "width": sizes["W"], "height": sizes["H"], "frames": "intensity" in arrays}
    return rep.problems, facts


# --- events.h5

_EVENT_DATASETS = tuple(f"events/{name}" for name in EVENT_FIELDS)  # one entry per event, so of one length


def _present_datasets(rep: _Report, path: Path, f: Any) -> dict[str, Any]:
    """The schema's datasets that are there with their dtype."""
    import h5py

    present = {}
    for name, dtype in EVENTS_SCHEMA.items():
        if name not in f:
            rep.add(path, f"dataset {name!r} is missing")
            continue
        ds = f[name]
        if not isinstance(ds, h5py.Dataset):
            rep.add(path, f"{name!r} is not a dataset")
            continue
        if ds.dtype != np.dtype(dtype):
            rep.add(path, f"{name} has dtype {ds.dtype}, expected {np.dtype(dtype)}")
            continue
        present[name] = ds
    return present


def validate_events(path: Path, render_facts: dict[str, Any] | None = None, rep: _Report | None = None) -> list[Problem]:
    """Problems of one ``events.h5`` (DSEC layout), optionally against its render's clock and size."""
    rep = rep if rep is not None else _Report()
    path = Path(path)
    try:
        f = open_events_file(path)
    except Exception as exc:
        rep.add(path, f"not a readable HDF5 file ({exc})")
        return rep.problems
    with f:
        present = _present_datasets(rep, path, f)
        lengths = {n: present[n].shape[0] for n in _EVENT_DATASETS if n in present and present[n].ndim == 1}
        for n in _EVENT_DATASETS:
            if n in present and present[n].ndim != 1:
                rep.add(path, f"{n} must be 1-D, has shape {present[n].shape}")
        if len(set(lengths.values())) > 1:
            rep.add(path, "events/x, y, t, p differ in length: " + ", ".join(f"{n} {k}" for n, k in lengths.items()))
        fmt = format_tag(f)
        if fmt != EVENTS_FORMAT:
            rep.add(path, f"format attribute is {fmt!r}, expected {EVENTS_FORMAT!r}")
        width = _attr_int(f.attrs, "width")
        height = _attr_int(f.attrs, "height")
        if width is None or height is None:
            rep.add(path, "root attributes width and height are missing")
        if render_facts is not None and width is not None and (width, height) != (render_facts["width"], render_facts["height"]):
            rep.add(path, f"sensor size {width}x{height} differs from the render's {render_facts['width']}x{render_facts['height']}")
        t_offset = 0
        if "t_offset" in present:
            if present["t_offset"].shape != ():
                rep.add(path, f"t_offset must be a scalar, has shape {present['t_offset'].shape}")
            else:
                t_offset = int(present["t_offset"][()])
        try:
            _check_event_values(rep, path, present, lengths, width, height, t_offset, render_facts)
        except Exception as exc:  # a damaged chunk: h5py raises OSError with the filter's message
            rep.add(path, f"events cannot be decoded ({type(exc).__name__}: {exc})")
    return rep.problems


def _attr_int(attrs: Any, name: str) -> int | None:
    try:
        return int(np.asarray(attrs[name]))
    except (KeyError, TypeError, ValueError):
        return None


def _check_event_values(
    rep: _Report,
    path: Path,
    present: dict[str, Any],
    lengths: dict[str, int],
    width: int | None,
    height: int | None,
    t_offset: int,
    render_facts: dict[str, Any] | None,
) -> None:
    """Order, bounds and ``ms_to_idx`` of the events, and their span against the render's clock."""
    n = min(lengths.values()) if lengths else 0
    t_all = None
    if "events/t" in present and present["events/t"].ndim == 1:
        t_all = present["events/t"][:n].astype(np.int64)
        _increasing(rep, path, "events/t", t_all, strict=False)
        if render_facts is not None and n:
            t_frames = render_facts["t_us"]
            lo, hi = int(t_all[0]) + t_offset, int(t_all[-1]) + t_offset
            if t_frames.size and (lo < int(t_frames[0]) or hi > int(t_frames[-1])):
                rep.add(path, f"events span {lo}..{hi} us, outside the frames' {int(t_frames[0])}..{int(t_frames[-1])} us")
    for name, limit, what in (("events/x", width, "width"), ("events/y", height, "height"), ("events/p", 2, "polarity")):
        if name not in present or present[name].ndim != 1 or limit is None:
            continue
        ds = present[name]
        n_bad, first = 0, None
        for s in range(0, n, _EVENT_BLOCK):
            v = ds[s : min(n, s + _EVENT_BLOCK)]
            bad = np.flatnonzero(v >= limit)
            if bad.size and first is None:
                first = s + int(bad[0])
            n_bad += bad.size
        if n_bad:
            rule = "must be 0 or 1" if what == "polarity" else f"must be < {what} {limit}"
            rep.add(path, f"{name}: {n_bad} value(s) out of bounds ({rule}), first at event {first}")
    if "ms_to_idx" in present and t_all is not None:
        ms = present["ms_to_idx"][:].astype(np.int64)
        if ms.ndim != 1:
            rep.add(path, f"ms_to_idx must be 1-D, has shape {ms.shape}")
            return
        want = np.searchsorted(t_all, 1000 * np.arange(ms.size, dtype=np.int64), side="left")
        wrong = np.flatnonzero(ms != want)
        if wrong.size:
            k = int(wrong[0])
            rep.add(path, f"ms_to_idx is wrong at {wrong.size} entr(ies): ms_to_idx[{k}] = {ms[k]}, the first event with t >= {1000 * k} us is {want[k]}")
        if n and ms.size and ms.size - 1 < int(t_all[-1]) // 1000:
            rep.add(path, f"ms_to_idx has {ms.size} entries and does not cover the last event at t = {int(t_all[-1])} us")


# --- the dataset


def _links_out(root: Path) -> dict[Path, str]:
    """Every symbolic link under ``root`` that leads out of it (or nowhere resolvable), with its target; links are not followed."""
    real = root.resolve()
    found = {}
    for folder, dirs, files in os.walk(root):  # a symlinked folder is listed in dirs, never entered
        for name in (*dirs, *files):
            path = Path(folder) / name
            if not path.is_symlink():
                continue
            try:
                target = path.resolve()
            except (OSError, RuntimeError):  # a loop of links
                found[path] = os.readlink(path)
                continue
            if target != real and real not in target.parents:
                found[path] = str(target)
    return found


def _through_link(path: Path, links: dict[Path, str]) -> bool:
    """Whether ``path`` is one of ``links`` or lies under one."""
    return any(link == path or link in path.parents for link in links)


def _reaches_out(path: Path, links: dict[Path, str]) -> bool:
    """Whether reading ``path`` (a file, or a folder's tree) would pass through one of ``links``."""
    return _through_link(path, links) or any(path in link.parents for link in links)


def _check_manifest_files(rep: _Report, ref: SequenceRef, checksums: bool, links: dict[Path, str]) -> set[str]:
    listed = ref.entry.get("files", {})
    if not ref.entry:
        rep.add(ref.path, f"sequence folder is not listed in {MANIFEST_NAME}")
    elif not ref.path.is_dir():
        rep.add(ref.path, f"listed in {MANIFEST_NAME} but the folder is missing")
        return set()
    for name, want in listed.items():
        p = ref.path / name
        if not p.exists():
            rep.add(p, f"listed in {MANIFEST_NAME} but missing")
            continue
        if not checksums or _reaches_out(p, links):
            continue
        try:
            got = file_digest(p)
        except OSError as exc:
            rep.add(p, f"cannot be read ({exc.strerror})")
            continue
        if got["size"] != want.get("size"):
            rep.add(p, f"size {got['size']} bytes differs from {want.get('size')} in {MANIFEST_NAME} (truncated or replaced)")
        elif got["sha256"] != want.get("sha256"):
            rep.add(p, f"sha256 {got['sha256'][:12]}... differs from {str(want.get('sha256'))[:12]}... in {MANIFEST_NAME} (content changed)")
    if ref.path.is_dir():
        for child in sorted(ref.path.iterdir()):
            if child.name.endswith(".partial"):
                rep.add(child, "leftover partial output of an interrupted run (rerun the stage to finish it)")
            elif child.name not in listed and ref.entry and child.name in (RENDER_NAME, EVENTS_NAME):
                rep.add(child, f"not recorded in {MANIFEST_NAME}")
    return set(listed)


def validate_dataset(root: Path, *, checksums: bool = True) -> list[Problem]:
    """Every problem of dataset folder ``root``, in sequence order; empty if it is sound.

    Args:
        root: the dataset folder (with ``dataset.json``).
        checksums: also compare sizes and sha256 with the manifest (reads every byte).
    """
    root = Path(root)
    rep = _Report()
    if not root.is_dir():
        rep.add(root, "no such dataset folder")
        return rep.problems
    links = _links_out(root)
    for link, target in sorted(links.items()):
        rep.add(link, f"symbolic link to {target}, outside the dataset folder; not followed (copy what it points to into the dataset)")
    if _reaches_out(root / MANIFEST_NAME, links):
        manifest = {"sequences": {}}
    elif not (root / MANIFEST_NAME).exists():
        rep.add(root / MANIFEST_NAME, "missing (every dataset folder has one; run `eventsim render`)")
        manifest = {"sequences": {}}
    else:
        try:
            manifest = load_manifest(root)
        except FormatError as exc:
            rep.add(root / MANIFEST_NAME, str(exc).split(": ", 1)[-1])
            manifest = {"sequences": {}}
    try:
        refs = find_sequences(root, manifest)
    except FormatError as exc:
        rep.add(root / MANIFEST_NAME, str(exc).split(": ", 1)[-1])
        return rep.problems
    if not refs:
        rep.add(root, "no sequences (no townNN/seq_NNNN folders and none listed)")
    for ref in refs:
        if _through_link(ref.path, links):
            continue  # its folder (or its town's) leads out of the dataset: reported above
        _check_manifest_files(rep, ref, checksums, links)
        facts = None
        if ref.render_path.exists():
            if not _reaches_out(ref.render_path, links):
                _, facts = validate_render(ref.render_path, rep)
        elif ref.path.is_dir() and RENDER_NAME not in ref.entry.get("files", {}):
            rep.add(ref.render_path, "missing (every sequence has one)")
        if ref.events_path.exists() and not _reaches_out(ref.events_path, links):
            validate_events(ref.events_path, facts, rep)
        elif facts is not None and not facts["frames"]:
            rep.add(ref.events_path, "missing, and its render.zarr was rendered without frames (--events without --keep-frames), "
                                     "so nothing can make it: render the sequence again with `eventsim render --overwrite --events`")
    return rep.problems
