"""``eventsim export --format eventscape``: a dataset in the folder layout of EventScape's download
plus the ``events/voxels`` folder that the released RAM Net loader reads (README.md, "Dataset tools").

::

    OUT/<split>/TownXX/sequence_K/                  split = train | val | test, K = sequence index
      rgb/data/TT_KKK_NNNN_image.png                RGB at the label times
      depth/data/TT_KKK_NNNN_depth.npy              (H, W) float32 z-depth, metres (far = max_depth_m)
      semantic/data/TT_KKK_NNNN_gt_labelIds.png     8-bit gray, class id (cv2.imread(...)[:, :, 0] reads it)
      events/data/TT_KKK_NNNN_events.npz            keys x, y (uint16), t (int64 us, render clock), p (bool, True = brighter)
      events/data/boundary_timestamps.txt           "index start_seconds end_seconds" of each event window
      events/voxels/TT_KKK_NNNN_voxel.npy           (NUM_BINS, H, W) float32 E2VID voxel grid of the same events (not normalised)
      vehicle_data/data/vehicle_data.npz            t_us and every vehicle field at the physics rate
      */timestamps.txt                              "index seconds" per line, in every data folder

Frame N is label N of render.zarr. Its event window is (label N-1, label N]: ``[label_t[N-1],
label_t[N])`` in microseconds, so the events of frame N end at the frame's time, as in EventScape,
where voxel grid, depth and image of an index share one timestamp. Frame 0's window is empty, and
events after the last label time belong to no frame and are not exported.

The voxel grids are those RAM Net's loaders build (:mod:`eventsim.voxel_grids`, re-exported by
``ramnet.representations``), unnormalised: the released loader normalises the non-zero entries
when it reads them (``normalize: true``).

Everything is written into ``OUT.partial`` and renamed to ``OUT`` at the end; an existing ``OUT``
is replaced only with ``overwrite``.
"""

import logging
import shutil
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from tqdm import tqdm

from eventsim.errors import ConfigError, FormatError
from eventsim.formats.events_h5 import EventsReader
from eventsim.formats.render_zarr import VEHICLE_FIELDS, open_render
from eventsim.tools.dataset import SequenceRef, find_sequences
from eventsim.voxel_grids import NUM_BINS, voxel_grids_by_time

__all__ = ["export_eventscape", "export_sequence", "eventscape_folder", "frame_prefix"]

log = logging.getLogger(__name__)

_BLOCK = 25  # label frames read at once


def eventscape_folder(ref: SequenceRef) -> Path:
    """``<split>/TownXX/sequence_K`` of a sequence, relative to the export root."""
    return Path(ref.split or "train") / f"Town{ref.town:02d}" / f"sequence_{ref.index}"


def frame_prefix(ref: SequenceRef, frame: int) -> str:
    """``TT_KKK_NNNN``: town, sequence and frame numbers of a file name (the loader globs ``*_NNNN_``)."""
    return f"{ref.town:02d}_{ref.index:03d}_{frame:04d}"


def _write_timestamps(folder: Path, t_us: np.ndarray) -> None:
    lines = [f"{i} {int(t) / 1e6:.6f}" for i, t in enumerate(t_us)]
    (folder / "timestamps.txt").write_text("\n".join(lines) + ("\n" if lines else ""))


def _imwrite(path: Path, image: np.ndarray) -> None:
    if not cv2.imwrite(str(path), image):
        raise OSError(f"{path}: OpenCV could not write the image")


def export_sequence(ref: SequenceRef, out_root: Path, *, voxels: bool = True) -> dict[str, Any]:
    """Export one sequence under ``out_root``; returns counts (frames, events exported)."""
    root = open_render(ref.render_path)
    if not ref.events_path.exists():
        raise FormatError(f"{ref.events_path}: missing; run `eventsim convert {ref.root}` before exporting")
    seq = out_root / eventscape_folder(ref)
    dirs = {name: seq / name / "data" for name in ("rgb", "depth", "semantic", "events", "vehicle_data")}
    dirs["voxels"] = seq / "events" / "voxels"
    for d in dirs.values():
        d.mkdir(parents=True, exist_ok=True)
    label_t = root["label_t_us"][:]
    n = len(label_t)
    height, width = root["depth"].shape[1:]
    for name in ("rgb", "depth", "semantic", "events"):
        _write_timestamps(dirs[name], label_t)
    starts = np.concatenate([label_t[:1], label_t[:-1]])
    (dirs["events"] / "boundary_timestamps.txt").write_text(
        "".join(f"{i} {int(a) / 1e6:.6f} {int(b) / 1e6:.6f}\n" for i, (a, b) in enumerate(zip(starts, label_t)))
    )
    if voxels:
        _write_timestamps(dirs["voxels"], label_t)
    n_events = 0
    with EventsReader(ref.events_path) as events:
        if (events.width, events.height) != (width, height):
            raise FormatError(f"{ref.events_path}: sensor {events.width}x{events.height} differs from the render's {width}x{height}")
        for s in range(0, n, _BLOCK):
            rgb, depth, sem = root["rgb"][s : s + _BLOCK], root["depth"][s : s + _BLOCK], root["semantic"][s : s + _BLOCK]
            for j in range(len(rgb)):
                k = s + j
                prefix = frame_prefix(ref, k)
                _imwrite(dirs["rgb"] / f"{prefix}_image.png", cv2.cvtColor(rgb[j], cv2.COLOR_RGB2BGR))
                np.save(dirs["depth"] / f"{prefix}_depth.npy", depth[j])
                _imwrite(dirs["semantic"] / f"{prefix}_gt_labelIds.png", sem[j])
                ev = events.slice(int(starts[k]), int(label_t[k]))
                n_events += len(ev["t"])
                np.savez(dirs["events"] / f"{prefix}_events.npz", x=ev["x"], y=ev["y"], t=ev["t"], p=ev["p"].astype(bool))
                if voxels:
                    grid = voxel_grids_by_time(ev["x"], ev["y"], ev["t"], ev["p"], np.array([starts[k], label_t[k]]),
                                               height=height, width=width, num_bins=NUM_BINS, normalize=False)[0]
                    np.save(dirs["voxels"] / f"{prefix}_voxel.npy", grid)
    veh = {"t_us": root["vehicle/t_us"][:]}
    veh.update({name: root[f"vehicle/{name}"][:] for name in VEHICLE_FIELDS})
    np.savez(dirs["vehicle_data"] / "vehicle_data.npz", **veh)
    _write_timestamps(dirs["vehicle_data"], veh["t_us"])
    return {"frames": n, "events": n_events}


def export_eventscape(root: Path, out: Path, *, overwrite: bool = False, voxels: bool = True, splits: tuple[str, ...] = ()) -> dict[str, Any]:
    """Export every converted sequence of dataset ``root`` to ``out`` in EventScape's layout.

    Args:
        root: the dataset folder.
        out: the export folder; must not exist unless ``overwrite``.
        overwrite: replace an existing ``out`` (only once the new export is complete).
        voxels: also write ``events/voxels`` (RAM Net's loader needs them).
        splits: only these splits (default: all).

    Returns a summary: sequences, frames and events exported. Raises ConfigError if ``out``
    exists without ``overwrite`` or lies inside ``root``; FormatError for an unreadable input.
    """
    root, out = Path(root).resolve(), Path(out).resolve()
    if out.exists() and not overwrite:
        raise ConfigError(f"{out} exists: pass --overwrite to replace it, or choose another OUT")
    if out == root or root in out.parents:
        raise ConfigError(f"{out} is inside the dataset folder {root}: choose an OUT outside it")
    refs = [r for r in find_sequences(root) if r.entry and (not splits or r.split in splits)]
    if not refs:
        raise FormatError(f"{root}: no sequences to export" + (f" in split(s) {', '.join(splits)}" if splits else ""))
    tmp = out.with_name(out.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    summary = {"sequences": 0, "frames": 0, "events": 0}
    try:
        for ref in tqdm(refs, desc="export eventscape", unit="seq", dynamic_ncols=True):
            counts = export_sequence(ref, tmp, voxels=voxels)
            summary["sequences"] += 1
            summary["frames"] += counts["frames"]
            summary["events"] += counts["events"]
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if out.exists():
        shutil.rmtree(out)
    tmp.rename(out)
    log.info("exported %d sequence(s), %d frames, %d events to %s", summary["sequences"], summary["frames"], summary["events"], out)
    return summary
