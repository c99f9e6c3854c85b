"""``eventsim info``: what a dataset holds, per split, town and sequence.

Reads every label frame once (depth range, class histogram) and the events' count and
attributes; frames and events themselves are not decoded. With ``stats`` it also reads every
event once, for the per-class event figures of :mod:`eventsim.tools.stats`.
"""

from pathlib import Path
from typing import Any

import numpy as np

from eventsim.errors import FormatError
from eventsim.formats.render_zarr import has_frames, open_render, weather_preset
from eventsim.tools.dataset import SequenceRef, find_sequences
from scenes.config import is_still, stopped

__all__ = ["sequence_info", "dataset_info", "format_info"]

_LABEL_BLOCK = 50  # label frames read at once (10 chunks)


def _label_stats(root: Any, max_depth_m: float) -> dict[str, Any]:
    depth, semantic = root["depth"], root["semantic"]
    n = depth.shape[0]
    d_min, d_max, sky, pixels = np.inf, -np.inf, 0, 0
    hist = np.zeros(256, np.int64)
    for s in range(0, n, _LABEL_BLOCK):
        d = depth[s : s + _LABEL_BLOCK]
        far = d >= max_depth_m
        sky += int(far.sum())
        pixels += d.size
        near = d[~far]
        if near.size:
            d_min, d_max = min(d_min, float(near.min())), max(d_max, float(near.max()))
        hist += np.bincount(semantic[s : s + _LABEL_BLOCK].ravel(), minlength=256)
    return {
        "depth_min_m": d_min if np.isfinite(d_min) else None,
        "depth_max_m": d_max if np.isfinite(d_max) else None,
        "far_fraction": sky / pixels if pixels else 0.0,
        "class_pixels": hist,
    }


def sequence_info(ref: SequenceRef) -> dict[str, Any]:
    """Duration, frame and label counts (and whether the frames were kept), events and rate, contrast thresholds, depth range, classes.

    Raises FormatError if the sequence's render.zarr is missing or off-schema.
    """
    root = open_render(ref.render_path)
    attrs = dict(root.attrs)
    rate = attrs["render_rate_hz"]
    n_frames = root["t_us"].shape[0]
    if isinstance(rate, str):  # "adaptive": frames where the image changes; the vehicle clock covers the sequence
        duration_s = root["vehicle/t_us"].shape[0] / attrs["physics_rate_hz"]
    else:
        duration_s = n_frames / rate
    max_depth = float(attrs.get("max_depth_m", 1000.0))
    stats = _label_stats(root, max_depth)
    classes = {int(k): v for k, v in attrs.get("classes", {}).items()}
    total = int(stats["class_pixels"].sum())
    histogram = {
        classes.get(i, f"id{i}"): round(int(c) / total, 6) for i, c in enumerate(stats["class_pixels"]) if c
    }
    cam = attrs.get("camera", {})
    speed = root["vehicle/speed"][:]
    info: dict[str, Any] = {
        "key": ref.key,
        "town": ref.town,
        "index": ref.index,
        "split": ref.split,
        "seed": attrs.get("seed"),
        "resolution": f"{cam.get('width')}x{cam.get('height')}",
        "duration_s": duration_s,
        "frames": n_frames,
        "frames_kept": has_frames(root),
        "render_rate_hz": rate,
        "labels": root["label_t_us"].shape[0],
        "label_rate_hz": attrs.get("label_rate_hz"),
        "vehicle_states": root["vehicle/t_us"].shape[0],
        "weather": attrs.get("weather"),
        "preset": weather_preset(attrs),
        # the ego car's stops (scenes.config.stopped); "still": stopped throughout
        "stopped_fraction": round(float(np.mean(stopped(speed))), 6) if speed.size else None,
        "still": is_still(speed) if speed.size else None,
        "depth_min_m": stats["depth_min_m"],
        "depth_max_m": stats["depth_max_m"],
        "max_depth_m": max_depth,
        "far_fraction": round(stats["far_fraction"], 6),
        "class_histogram": dict(sorted(histogram.items(), key=lambda kv: -kv[1])),
        "events": None,
        "event_rate_hz": None,
        "contrast_threshold_pos": None,
        "contrast_threshold_neg": None,
    }
    if ref.events_path.exists():
        from eventsim.formats.events_h5 import EventsReader

        with EventsReader(ref.events_path) as reader:
            n_events = len(reader)
            ev_attrs = dict(reader.attrs)
        info.update(
            events=n_events,
            event_rate_hz=n_events / duration_s,
            contrast_threshold_pos=_float(ev_attrs.get("contrast_threshold_pos")),
            contrast_threshold_neg=_float(ev_attrs.get("contrast_threshold_neg")),
        )
    return info


def _float(v: Any) -> float | None:
    return None if v is None else float(np.asarray(v))


def dataset_info(root: Path, *, stats: bool = False) -> dict[str, Any]:
    """Info of every sequence of ``root`` and totals per split and town; with ``stats``, also ``stats``
    (:func:`eventsim.tools.stats.dataset_stats` of the readable sequences).

    A sequence that cannot be read is listed under ``unreadable`` with the reason (``validate``
    says more), so one damaged file does not hide the rest.
    """
    refs = find_sequences(root)
    sequences, unreadable = [], {}
    for ref in refs:
        try:
            sequences.append(sequence_info(ref))
        except (FormatError, OSError, KeyError) as exc:
            unreadable[ref.key] = str(exc)
    splits: dict[str, dict[str, Any]] = {}
    for s in sequences:
        tot = splits.setdefault(s["split"], {"sequences": 0, "towns": {}, "weather": {}, "still": 0, "duration_s": 0.0, "frames": 0,
                                             "labels": 0, "events": 0})
        tot["sequences"] += 1
        tot["towns"][s["town"]] = tot["towns"].get(s["town"], 0) + 1
        preset = s["preset"] or "unknown"
        tot["weather"][preset] = tot["weather"].get(preset, 0) + 1
        tot["still"] += bool(s["still"])
        for k in ("duration_s", "frames", "labels"):
            tot[k] += s[k]
        tot["events"] += s["events"] or 0
    for tot in splits.values():
        tot["event_rate_hz"] = tot["events"] / tot["duration_s"] if tot["duration_s"] else 0.0
    result = {"root": str(root), "splits": splits, "sequences": sequences, "unreadable": unreadable}
    if stats:
        from eventsim.tools.stats import dataset_stats

        result["stats"] = dataset_stats([ref for ref in refs if ref.key not in unreadable])
    return result


def _fmt_events(n: int | None, rate: float | None) -> str:
    if n is None:
        return "no events"
    return f"{n:,} events ({rate / 1e6:.3g} Mev/s)"


def rate_text(rate: Any, frames: int | None = None, duration_s: float | None = None) -> str:
    """A render's ``render_rate_hz`` in words: "500 Hz", or "adaptive" (frame timing), with its mean rate
    when ``frames`` and ``duration_s`` are given."""
    if not isinstance(rate, str):
        return f"{rate} Hz"
    mean = f", mean {frames / duration_s:.0f} Hz" if frames is not None and duration_s else ""
    return f"{rate}{mean}"


def _fmt_stops(s: dict[str, Any]) -> str:
    if s["still"] is None:
        return "no vehicle data"
    return "still (the car never moves)" if s["still"] else f"stopped {100 * s['stopped_fraction']:.0f}%"


def format_info(info: dict[str, Any], *, classes: int = 4) -> str:
    """The short human summary: one line per split, then one per sequence; then the stats tables, if any."""
    lines = [f"dataset {info['root']}"]
    # str: a sequence of a town the world does not know has no split (None)
    for split in ("train", "val", "test", *sorted(set(info["splits"]) - {"train", "val", "test"}, key=str)):
        tot = info["splits"].get(split)
        if not tot:
            continue
        towns = ", ".join(f"town{t:02d}: {n}" for t, n in sorted(tot["towns"].items()))
        lines.append(
            f"{str(split):5s}  {tot['sequences']} sequences ({towns}), {tot['duration_s']:.1f} s, {tot['frames']} frames, "
            f"{tot['labels']} labels, {_fmt_events(tot['events'], tot['event_rate_hz'])}; "
            f"weather {', '.join(f'{w} {n}' for w, n in sorted(tot['weather'].items()))}; {tot['still']} still"
        )
    for s in info["sequences"]:
        c = s["contrast_threshold_pos"]
        thr = "" if c is None else f", C={c:.3f}" + ("" if s["contrast_threshold_neg"] == c else f"/{s['contrast_threshold_neg']:.3f}")
        dr = "depth n/a" if s["depth_min_m"] is None else f"depth {s['depth_min_m']:.1f}-{s['depth_max_m']:.1f} m"
        top = ", ".join(f"{k} {100 * v:.0f}%" for k, v in list(s["class_histogram"].items())[:classes])
        lines.append(
            f"  {s['key']} [{s['split']}] {s['preset'] or 'unknown'}, {_fmt_stops(s)}, "
            f"{s['resolution']} {s['duration_s']:.2f} s, {s['frames']} frames @ {rate_text(s['render_rate_hz'], s['frames'], s['duration_s'])}"
            f"{'' if s['frames_kept'] else ' (not kept)'}, "
            f"{s['labels']} labels, {_fmt_events(s['events'], s['event_rate_hz'])}{thr}, {dr} "
            f"(far {100 * s['far_fraction']:.0f}%), {top}"
        )
    for key, reason in info["unreadable"].items():
        lines.append(f"  {key}: unreadable: {reason}")
    if "stats" in info:
        from eventsim.tools.stats import format_stats

        lines += ["", format_stats(info["stats"])]
    return "\n".join(lines)
