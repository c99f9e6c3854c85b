"""``eventsim info --stats``: where the events fall, per semantic class; the depth histogram; the weather mix.

The figures say whether the data looks like a real camera's (docs/REALISM.md): a road that gives
no events, or a sky that gives many, shows here before a model learns it.

Attribution of an event to a class. The labels come at ``label_rate_hz`` (25 Hz: every 40 ms).
Label frame N at time t(N) stands for the window (t(N-1), t(N)]: an event at time t in that
window, at pixel (x, y), counts for class ``semantic[N, y, x]``, i.e. the label frame nearest in
time at or after the event. Label 0 has no window before it, so events at t <= t(0) and after
the last label are not attributed (``events_outside`` counts them). Every per-class and depth
figure is over the counted label frames 1..N-1, each pixel of each counted frame once:

- ``events_per_pixel_s``: events of the class / (pixels of the class x window length), summed
  over the windows; a pixel-window is one pixel of one counted label frame.
- ``no_event_share``: the share of the class's pixel-windows in which that pixel has no event.
- ``steady_sky_events_per_pixel_s``: the same rate over the pixel-windows that are sky, and at
  least ``STEADY_SKY_MARGIN_PX`` pixels from anything that is not, at both ends of the window
  (label N-1 and N). An edge that sweeps across the sky within a window fires the pixels it
  crosses, and those labelled sky at t(N) count for the sky above; an anti-aliased edge also
  changes the pixels its footprint overlaps though their centres see sky. The steady sky leaves
  both out, so it counts the events of the sky itself (aliasing, popping geoms, the sky's own
  rendering) rather than of the objects moving in front of it.
- depth bins of the same pixels: [0, 10), [10, 30), [30, 100), [100, 250), [250, max_depth_m)
  metres, and ``sky`` (depth >= max_depth_m, which the renderer writes for sky and anything
  farther); as shares of all pixels and of the non-sky pixels.

A sequence without events.h5 still gives its class pixels, depth and weather (the event figures
are over the sequences with events). Reads one label chunk and the events of its windows at a
time, so memory stays bounded however long the sequence.
"""

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from eventsim.formats.events_h5 import EventsReader
from eventsim.formats.render_zarr import open_render, weather_preset
from eventsim.tools.dataset import SequenceRef
from scenes import CLASSES, SemanticClass

__all__ = ["DEPTH_EDGES_M", "DEPTH_BINS", "STEADY_SKY_MARGIN_PX", "StatsCounts", "sequence_counts", "dataset_stats", "format_stats"]

# Upper edges of the depth bins below max_depth_m; the last bin runs to max_depth_m, then sky.
DEPTH_EDGES_M = (10.0, 30.0, 100.0, 250.0)
DEPTH_BINS = ("0-10", "10-30", "30-100", "100-250", "250-max", "sky")
_N_IDS = 256  # semantic ids are uint8
_LABELS_PER_READ = 5  # one zarr chunk of the label arrays (docs/FORMAT.md)
# The steady sky keeps this far from other classes: past a 2x2-supersampled pixel's footprint
# (half a pixel) and a sub-pixel edge motion.
STEADY_SKY_MARGIN_PX = 2
# Presets whose name starts so are the clear ones (scenes/weather.py): the far-field share is also
# given over them alone, where no fog hides the distance.
_CLEAR_PREFIX = "clear"


def _zeros() -> np.ndarray:
    return np.zeros(_N_IDS, np.int64)


@dataclass
class StatsCounts:
    """Raw counts that add up over sequences; every ratio is taken from the sums, never averaged.

    Attributes:
        sequences: sequences counted.
        label_pixels: (256,) pixel-windows per class id (every sequence).
        depth_pixels: (6,) pixel-windows per depth bin (DEPTH_BINS).
        depth_pixels_clear: the same over the sequences whose weather preset is a clear one.
        event_sequences: sequences with events.h5.
        event_pixels: (256,) pixel-windows per class in the sequences with events.
        pixel_us: (256,) pixel-microseconds per class (pixel-windows x window length), same sequences.
        events: (256,) events attributed per class.
        silent: (256,) pixel-windows with no event, per class.
        events_outside: events at or before the first label or after the last one (not attributed).
        window_us: window lengths seen (normally one value, the label period).
        seconds: duration covered by the counted windows.
        presets: sequences per weather preset name.
        steady_sky_pixel_us, steady_sky_events: pixel-microseconds of the pixel-windows that are
            open sky (module docstring) at both ends of their window, and the events in them.
    """

    sequences: int = 0
    label_pixels: np.ndarray = field(default_factory=_zeros)
    depth_pixels: np.ndarray = field(default_factory=lambda: np.zeros(len(DEPTH_BINS), np.int64))
    depth_pixels_clear: np.ndarray = field(default_factory=lambda: np.zeros(len(DEPTH_BINS), np.int64))
    event_sequences: int = 0
    event_pixels: np.ndarray = field(default_factory=_zeros)
    pixel_us: np.ndarray = field(default_factory=_zeros)
    events: np.ndarray = field(default_factory=_zeros)
    silent: np.ndarray = field(default_factory=_zeros)
    events_outside: int = 0
    window_us: set[int] = field(default_factory=set)
    seconds: float = 0.0
    presets: Counter = field(default_factory=Counter)
    steady_sky_pixel_us: int = 0
    steady_sky_events: int = 0

    def add(self, other: "StatsCounts") -> None:
        """Add ``other``'s counts to these."""
        for name in ("sequences", "event_sequences", "events_outside", "seconds", "steady_sky_pixel_us", "steady_sky_events"):
            setattr(self, name, getattr(self, name) + getattr(other, name))
        for name in ("label_pixels", "depth_pixels", "depth_pixels_clear", "event_pixels", "pixel_us", "events", "silent"):
            getattr(self, name).__iadd__(getattr(other, name))
        self.window_us |= other.window_us
        self.presets.update(other.presets)


def _depth_bins(depth_m: np.ndarray, max_depth_m: float) -> np.ndarray:
    """(len(DEPTH_BINS),) pixel counts of ``depth_m`` per bin; depth >= max_depth_m is sky."""
    idx = np.digitize(depth_m, DEPTH_EDGES_M)
    idx[depth_m >= max_depth_m] = len(DEPTH_BINS) - 1
    return np.bincount(idx.ravel(), minlength=len(DEPTH_BINS))


def _open_sky(semantic: np.ndarray) -> np.ndarray:
    """(H, W) bool: sky pixels at least STEADY_SKY_MARGIN_PX (chessboard distance) from any other class."""
    k = 2 * STEADY_SKY_MARGIN_PX + 1
    sky = (semantic == SemanticClass.SKY).astype(np.uint8)
    # the image border is not an edge: pad with sky
    return cv2.erode(sky, np.ones((k, k), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=1).astype(bool)


def _window_counts(counts: StatsCounts, semantic: np.ndarray, steady: np.ndarray, pix: np.ndarray, window_us: int) -> None:
    """Add one window: ``semantic`` (H, W) its label, ``steady`` (H, W) its steady open sky, ``pix`` the flat pixel index of each event."""
    flat, steady = semantic.ravel(), steady.ravel()
    counts.events += np.bincount(flat[pix], minlength=_N_IDS)
    fired = np.zeros(flat.size, bool)
    fired[pix] = True
    counts.silent += np.bincount(flat[~fired], minlength=_N_IDS)
    counts.steady_sky_pixel_us += int(steady.sum()) * int(window_us)
    counts.steady_sky_events += int(steady[pix].sum())


def sequence_counts(ref: SequenceRef) -> StatsCounts:
    """The counts of one sequence (module docstring: which event counts for which class).

    Raises FormatError if render.zarr or events.h5 cannot be read.
    """
    root = open_render(ref.render_path)
    attrs = dict(root.attrs)
    max_depth_m = float(attrs.get("max_depth_m", 1000.0))
    preset = weather_preset(attrs) or "unknown"
    label_t = np.asarray(root["label_t_us"][:], np.int64)
    semantic, depth = root["semantic"], root["depth"]
    counts = StatsCounts(sequences=1, presets=Counter({preset: 1}))
    clear = preset.startswith(_CLEAR_PREFIX)
    reader = EventsReader(ref.events_path) if ref.events_path.exists() else None
    try:
        attributed = 0
        open_before = None  # the open sky of the label before the current window
        for chunk in range(0, len(label_t), _LABELS_PER_READ):
            n0, n1 = max(chunk, 1), min(chunk + _LABELS_PER_READ, len(label_t))
            sem = np.asarray(semantic[chunk:n1])  # chunk by chunk: each zarr chunk is decoded once
            open_sky = [_open_sky(s) for s in sem]
            if chunk == 0:  # label 0 stands for no window: it is only the first window's "before"
                open_before, sem, open_sky = open_sky[0], sem[1:], open_sky[1:]
            if n0 >= n1:
                continue
            bins = _depth_bins(np.asarray(depth[n0:n1]), max_depth_m)
            counts.depth_pixels += bins
            if clear:
                counts.depth_pixels_clear += bins
            width = sem.shape[2]
            windows = np.diff(label_t[n0 - 1 : n1])
            counts.window_us.update(int(w) for w in np.unique(windows))
            counts.seconds += float(windows.sum()) / 1e6
            for k in range(n1 - n0):
                pixels = np.bincount(sem[k].ravel(), minlength=_N_IDS)
                counts.label_pixels += pixels
                if reader is not None:
                    counts.event_pixels += pixels
                    counts.pixel_us += pixels * windows[k]
            if reader is None:
                continue
            # (t(n0-1), t(n1-1)] as the reader's half-open [start, end) in integer microseconds
            ev = reader.slice(int(label_t[n0 - 1]) + 1, int(label_t[n1 - 1]) + 1)
            ends = np.searchsorted(ev["t"], label_t[n0:n1], side="right")
            pix = ev["y"].astype(np.int64) * width + ev["x"]
            start = 0
            for k, end in enumerate(ends):
                _window_counts(counts, sem[k], open_before & open_sky[k], pix[start:end], int(windows[k]))
                open_before = open_sky[k]
                start = end
            attributed += len(pix)
        if reader is not None:
            counts.event_sequences = 1
            counts.events_outside = len(reader) - attributed
    finally:
        if reader is not None:
            reader.close()
    return counts


def _share(part: np.ndarray | int, whole: np.ndarray | int) -> Any:
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.asarray(whole) > 0, np.asarray(part) / np.maximum(whole, 1), np.nan)


def _class_name(class_id: int) -> str:
    return CLASSES.get(class_id, f"id{class_id}")


def _finite(v: float) -> float | None:
    return None if not np.isfinite(v) else float(v)


def _summary(counts: StatsCounts) -> dict[str, Any]:
    """The JSON figures of one group of sequences (ratios of the summed counts)."""
    total_pixels = int(counts.label_pixels.sum())
    total_events = int(counts.events.sum())
    rate = _share(counts.events * 1e6, counts.pixel_us)
    silent = _share(counts.silent, counts.event_pixels)
    pixel_share = _share(counts.label_pixels, total_pixels)
    event_share = _share(counts.events, total_events)
    classes = {}
    for cid in np.argsort(-counts.label_pixels, kind="stable"):
        if counts.label_pixels[cid] == 0:
            break
        classes[_class_name(int(cid))] = {
            "pixel_share": _finite(pixel_share[cid]),
            "event_share": _finite(event_share[cid]) if counts.event_sequences else None,
            "events_per_pixel_s": _finite(rate[cid]),
            "no_event_share": _finite(silent[cid]),
            "events": int(counts.events[cid]),
            "pixel_windows": int(counts.label_pixels[cid]),
        }
    depth = counts.depth_pixels
    sky = int(depth[-1])
    road, building = rate[SemanticClass.ROAD], rate[SemanticClass.BUILDING]
    return {
        "sequences": counts.sequences,
        "sequences_with_events": counts.event_sequences,
        "seconds": counts.seconds,
        "window_ms": sorted(w / 1000 for w in counts.window_us),
        "events": total_events,
        "events_outside": counts.events_outside,
        "events_per_pixel_s": _finite(_share(total_events * 1e6, counts.pixel_us.sum())),
        "road_to_building": _finite(road / building) if np.isfinite(road) and building > 0 else None,
        "steady_sky_events_per_pixel_s": _finite(_share(counts.steady_sky_events * 1e6, counts.steady_sky_pixel_us)),
        "classes": classes,
        "depth_share": dict(zip(DEPTH_BINS, map(_finite, _share(depth, depth.sum())))),
        "depth_share_non_sky": dict(zip(DEPTH_BINS[:-1], map(_finite, _share(depth[:-1], depth.sum() - sky)))),
        "far_share_non_sky_clear": _finite(_share(counts.depth_pixels_clear[-2], counts.depth_pixels_clear[:-1].sum())),
        "presets": dict(sorted(counts.presets.items())),
    }


def dataset_stats(refs: list[SequenceRef]) -> dict[str, Any]:
    """Figures per town (``town01`` ...) and over all (``all``) of the sequences ``refs``, and per sequence, plus the definitions.

    A group's rates pool its sequences (summed events over summed pixel-seconds), so a sequence
    weighs by its pixels of the class; ``sequences`` has each one's own figures, for the spread.
    Raises FormatError (naming the file) if a sequence cannot be read.
    """
    towns: dict[int, StatsCounts] = {}
    overall = StatsCounts()
    sequences = {}
    for ref in refs:
        c = sequence_counts(ref)
        sequences[ref.key] = _summary(c)
        towns.setdefault(ref.town, StatsCounts()).add(c)
        overall.add(c)
    groups = {f"town{t:02d}": _summary(c) for t, c in sorted(towns.items())}
    groups["all"] = _summary(overall)
    return {
        "attribution": "an event at t in (t(N-1), t(N)] counts for label frame N's class at its pixel; frames 1..N-1 counted",
        "depth_bins_m": {"edges": list(DEPTH_EDGES_M), "names": list(DEPTH_BINS), "sky": "depth >= max_depth_m"},
        "groups": groups,
        "sequences": sequences,
    }


def _pct(v: float | None, digits: int = 1) -> str:
    return "-" if v is None else f"{100 * v:.{digits}f}%"


def _num(v: float | None) -> str:
    return "-" if v is None else f"{v:.3g}"


def _class_table(name: str, g: dict[str, Any], min_share: float) -> list[str]:
    presets = ", ".join(f"{p} {n}" for p, n in g["presets"].items())
    window = "/".join(f"{w:g}" for w in g["window_ms"]) or "-"
    lines = [
        f"{name}: {g['sequences']} sequence(s) ({g['sequences_with_events']} with events), {g['seconds']:.1f} s, "
        f"{_num(g['events_per_pixel_s'])} events per pixel per second, road/building {_num(g['road_to_building'])}, "
        f"steady sky {_num(g['steady_sky_events_per_pixel_s'])}; presets: {presets}",
        "",
        f"| class | pixels | events | events/pixel/s | pixels with no event in {window} ms |",
        "|---|--:|--:|--:|--:|",
    ]
    for cls, c in g["classes"].items():
        if c["pixel_share"] is not None and c["pixel_share"] >= min_share:
            lines.append(f"| {cls} | {_pct(c['pixel_share'])} | {_pct(c['event_share'])} | {_num(c['events_per_pixel_s'])} | "
                         f"{_pct(c['no_event_share'])} |")
    return lines + [""]


def _depth_table(groups: dict[str, Any]) -> list[str]:
    head = " | ".join("sky" if b == "sky" else f"{b} m" for b in DEPTH_BINS)
    lines = [f"| depth: share of all pixels, of non-sky pixels | {head} | 250-max of non-sky, clear presets |",
             "|---|" + "--:|" * (len(DEPTH_BINS) + 1)]
    for name, g in groups.items():
        lines.append(f"| {name} | " + " | ".join(_pct(g["depth_share"][b], 2) for b in DEPTH_BINS) + f" | {_pct(g['far_share_non_sky_clear'], 2)} |")
        lines.append(f"| {name} non-sky | " + " | ".join(_pct(g["depth_share_non_sky"][b], 2) for b in DEPTH_BINS[:-1]) + " | | |")
    return lines


def format_stats(stats: dict[str, Any], *, min_share: float = 0.001) -> str:
    """Markdown tables (they paste into docs/): per group the classes with at least ``min_share`` of the pixels, then depth."""
    lines = []
    for name, g in stats["groups"].items():
        lines += _class_table(name, g, min_share)
    return "\n".join(lines + _depth_table(stats["groups"]))
