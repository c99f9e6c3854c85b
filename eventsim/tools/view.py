"""``eventsim view``: a preview video (mp4) and a contact sheet (PNG) of one sequence.

Each picture is four tiles side by side at one label time: the events of the window ending
there (blue = brighter, red = darker, on white), the gray frame (``label_gray``: kept frames or not), the depth colour map (log
scale, near = bright, far black) and the semantic labels in CARLA's palette, with the time and
the event count written below.
"""

import logging
import math
import os
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from eventsim.errors import ConfigError
from eventsim.formats.render_zarr import label_gray, open_render, weather_preset
from eventsim.tools.dataset import SequenceRef
from eventsim.tools.info import rate_text
from eventsim.viz import colorize_depth, colorize_semantic, side_by_side

__all__ = ["events_image", "preview_frame", "make_preview"]

log = logging.getLogger(__name__)

_BLUE = np.array([0, 0, 255], np.uint8)  # RGB
_RED = np.array([255, 0, 0], np.uint8)
_CAPTION_H = 24
_FPS_RANGE = (0.01, 1000.0)  # what OpenCV's mp4v writer opens (MPEG-4 time bases stop at 1/65535 s)


def events_image(x: np.ndarray, y: np.ndarray, p: np.ndarray, height: int, width: int) -> np.ndarray:
    """(H, W, 3) uint8 RGB: white, a pixel whose last event was brighter blue, darker red."""
    img = np.full((height, width, 3), 255, np.uint8)
    if len(x):
        # later events overwrite earlier ones at the same pixel (events are time-sorted)
        img[y.astype(np.intp), x.astype(np.intp)] = np.where(p[:, None] > 0, _BLUE, _RED)
    return img


def _caption(image: np.ndarray, texts: list[tuple[int, str]]) -> np.ndarray:
    """``image`` with a black bar below it holding each text at its x offset."""
    bar = np.zeros((_CAPTION_H, image.shape[1], 3), np.uint8)
    for x, text in texts:
        cv2.putText(bar, text, (x + 6, 17), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return np.concatenate([image, bar], axis=0)


def preview_frame(
    ev: dict[str, np.ndarray] | None, gray: np.ndarray, depth_m: np.ndarray, semantic: np.ndarray, *, t_us: int, window_us: int, max_depth_m: float, scale: int
) -> np.ndarray:
    """One preview picture (RGB): events | gray | depth | semantic, scaled by ``scale``, captioned below."""
    h, w = gray.shape
    tiles = [
        events_image(ev["x"], ev["y"], ev["p"], h, w) if ev is not None else np.full((h, w, 3), 128, np.uint8),
        np.repeat(gray[..., None], 3, axis=2),
        colorize_depth(depth_m, max_depth_m=max_depth_m),
        colorize_semantic(semantic),
    ]
    if scale > 1:
        tiles = [cv2.resize(t, (w * scale, h * scale), interpolation=cv2.INTER_NEAREST) for t in tiles]
    tw = w * scale
    events_text = "no events.h5" if ev is None else f"{len(ev['t'])} events / {window_us / 1000:g} ms"
    texts = [(0, f"t={t_us / 1e6:.3f}s {events_text}"), (tw, "gray"), (2 * tw, "depth (log, near bright)"), (3 * tw, "semantic")]
    return _caption(side_by_side(*tiles), texts)


def _partial(path: Path) -> Path:
    """Where ``path`` is written before it is complete: hidden, same suffix (OpenCV picks the format by it)."""
    return path.with_name(f".{path.stem}.partial{path.suffix}")


def _auto_scale(height: int) -> int:
    return max(1, -(-192 // height))


def make_preview(ref: SequenceRef, out_prefix: Path, *, window_ms: float | None = None, fps: float | None = None, sheet_rows: int = 6, scale: int | None = None) -> dict[str, Any]:
    """Write ``out_prefix.mp4`` (one picture per label frame) and ``out_prefix.png`` (contact sheet).

    Args:
        ref: the sequence.
        out_prefix: output path without suffix.
        window_ms: event window ending at each label time (default: the label period).
        fps: video frame rate, 0.01 to 1000 (default: the label rate, i.e. real time).
        sheet_rows: pictures in the contact sheet, evenly spaced in time.
        scale: integer upscaling of each tile (default: to at least 192 pixels high).

    Returns the two paths and the number of video frames. Raises ConfigError for an option out of
    range (before anything is read) and FormatError for an unreadable sequence.
    """
    if window_ms is not None and not (math.isfinite(window_ms) and window_ms > 0):
        raise ConfigError(f"--window-ms must be a finite number > 0, got {window_ms}; leave it out for the label period")
    if fps is not None and not _FPS_RANGE[0] <= fps <= _FPS_RANGE[1]:  # NaN fails both comparisons
        raise ConfigError(f"--fps must be between {_FPS_RANGE[0]:g} and {_FPS_RANGE[1]:g} frames per second, got {fps}; "
                          "leave it out for real time (the label rate)")
    if sheet_rows < 1:
        raise ConfigError(f"--sheet-rows must be >= 1, got {sheet_rows}")
    root = open_render(ref.render_path)
    attrs = dict(root.attrs)
    label_rate = float(attrs["label_rate_hz"])
    window_us = int(round((window_ms if window_ms is not None else 1000.0 / label_rate) * 1000))
    if window_us <= 0:
        raise ConfigError(f"--window-ms must be at least 0.001 (one microsecond), got {window_ms}")
    fps = label_rate if fps is None else fps
    n_frames = root["t_us"].shape[0]
    label_t = root["label_t_us"][:]
    n, h, w = root["depth"].shape
    scale = scale or _auto_scale(h)
    max_depth = float(attrs.get("max_depth_m", 1000.0))
    out_prefix = Path(out_prefix)
    try:
        out_prefix.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {out_prefix}: cannot create the folder {out_prefix.parent} ({exc.strerror or exc}); "
                          "choose a folder you can write") from exc
    reader = None
    if ref.events_path.exists():
        from eventsim.formats.events_h5 import EventsReader

        reader = EventsReader(ref.events_path)
    video_path, sheet_path = out_prefix.with_suffix(".mp4"), out_prefix.with_suffix(".png")
    sheet_idx = set(np.unique(np.linspace(0, n - 1, min(sheet_rows, n)).round().astype(int)).tolist())
    sheet: list[np.ndarray] = []
    writer = None
    try:
        try:
            for k in range(n):
                t = int(label_t[k])
                ev = reader.slice(t - window_us, t) if reader is not None else None
                pic = preview_frame(ev, label_gray(root, np.array([k]))[0], root["depth"][k], root["semantic"][k],
                                    t_us=t, window_us=window_us, max_depth_m=max_depth, scale=scale)
                if writer is None:
                    writer = cv2.VideoWriter(str(_partial(video_path)), cv2.VideoWriter_fourcc(*"mp4v"), fps, (pic.shape[1], pic.shape[0]))
                    if not writer.isOpened():
                        raise ConfigError(f"{video_path}: OpenCV cannot write an mp4 (mp4v) there; choose a writable folder with --out")
                writer.write(cv2.cvtColor(pic, cv2.COLOR_RGB2BGR))
                if k in sheet_idx:
                    sheet.append(pic)
        finally:
            if writer is not None:
                writer.release()
            if reader is not None:
                reader.close()
        weather = weather_preset(attrs) or ""
        title = _caption(np.zeros((0, sheet[0].shape[1], 3), np.uint8),
                         [(0, f"{ref.key}  [{ref.split}]  {w}x{h}, {n_frames} frames @ {rate_text(attrs['render_rate_hz'])}, weather {weather}")])
        if not cv2.imwrite(str(_partial(sheet_path)), cv2.cvtColor(np.concatenate([title, *sheet], axis=0), cv2.COLOR_RGB2BGR)):
            raise ConfigError(f"{sheet_path}: OpenCV could not write the contact sheet (a full disk?); choose another folder with --out")
        os.replace(_partial(video_path), video_path)
        os.replace(_partial(sheet_path), sheet_path)
    finally:
        for path in (video_path, sheet_path):
            if _partial(path).exists():  # unlink(missing_ok=True) still fails on a read-only file system
                _partial(path).unlink()
    log.info("wrote %s (%d frames at %g fps) and %s", video_path, n, fps, sheet_path)
    return {"video": video_path, "sheet": sheet_path, "frames": n}
