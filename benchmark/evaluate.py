"""Streaming evaluation per frame index (paper Sec. V-A/B, Fig. 4b-c).

Every test sequence is played in time order, one voxel grid (40 ms, 25 Hz) at a time, and a frame
every K grids (K = 5 at 5 Hz, 25 at 1 Hz); the state is carried through the whole recording and reset
per recording (released ``test.py``). The frame arrives at the time of the K-th grid, after it.
**Frame index** n of a prediction = the grids seen since the last frame: 0 right after a frame, then
1 .. K-1 after each grid. What each model predicts (the paper's Sec. V-A):

* RAM Net: after every grid (index ``j mod K``; the grid at a frame time gives index K, the paper's
  "frame index 5"), and after the frame (index 0);
* E: after every grid; the grid at the frame time is its index 0 ("the most recent voxel grid");
* E+I: after every grid stacked with the last frame seen; at a frame time with the new frame (index 0);
* I and E+I no recurrency: once per frame (index 0 only); E+I no recurrency reads one voxel grid of the
  last 200 ms of events (its training input) at every test frame rate, also at 1 Hz.

Metrics (:mod:`benchmark.metrics`) compare the prediction with the label at the grid's time, in metres.
The first ``warmup_grids`` grids of a recording (10 = the two packages ``test.py`` skips) and every grid
before the first frame are run but not scored. A constant prediction (the training set's mean log
depth) is scored on the same frames. Timing: ms per voxel-grid update and per image update, each
including the decode after it, measured in this loop (batch 1, full frame).
"""

import logging
import time
from collections import defaultdict
from pathlib import Path
from typing import Any, Optional

import numpy as np
import torch
from tqdm import tqdm

from ramnet.baselines import FeedForwardUNet
from ramnet.datasets import StreamDataset
from ramnet.ramnet import RAMNet
from ramnet.representations import DepthEncoding

from benchmark.metrics import MetricAccumulator, frame_metrics, valid_mask

__all__ = ["evaluate", "mean_log_depth", "qualitative_picks"]

log = logging.getLogger(__name__)

#: the frame rate of training: E+I no recurrency always sees one grid of the last 1 / 5 Hz = 200 ms.
TRAIN_FRAME_RATE_HZ = 5.0


def mean_log_depth(root: Path, keys: list[str], max_depth_m: float, *, label_stride: int = 5) -> float:
    """Mean of ln(depth) over the valid pixels of every ``label_stride``-th label of ``keys``."""
    import eventsim

    total, count = 0.0, 0
    for key in keys:
        depth = eventsim.open_render(Path(root) / key / "render.zarr")["depth"]
        for i in range(0, depth.shape[0], label_stride):
            d = np.asarray(depth[i], np.float64)
            m = valid_mask(d, max_depth_m)
            total += float(np.log(d[m]).sum())
            count += int(m.sum())
    if count == 0:
        raise ValueError(f"no valid depth pixel in the training labels of {keys}")
    return total / count


def qualitative_picks(root: Path, keys: list[str], k: int, warmup_grids: int, n: int) -> list[tuple[str, int]]:
    """``n`` (key, grid j) frame times spread over the test sequences, for the qualitative figure."""
    candidates = []
    for key in keys:
        n_grids = len(StreamDataset(root, key, frame_rate_hz=25.0 / k))
        frames = [j for j in range(k, n_grids + 1, k) if j > warmup_grids]
        candidates.append(frames)
    picks: list[tuple[str, int]] = []
    for round_ in range(n):
        for key, frames in zip(keys, candidates):
            if len(picks) < n and frames:
                picks.append((key, frames[(round_ * 7 + len(frames) // 2) % len(frames)]))
    return picks


class _Runner:
    """One model in the stream: its state and what it predicts at each input."""

    def __init__(self, name: str, model: torch.nn.Module) -> None:
        self.name, self.model = name, model
        self.kind = "ramnet" if isinstance(model, RAMNet) else ("ff" if isinstance(model, FeedForwardUNet) else model.mode)
        self.times: dict[str, list[float]] = defaultdict(list)
        self.reset()

    def reset(self) -> None:
        self.state: Any = None
        self.last_image: Optional[torch.Tensor] = None

    def _timed(self, what: str, fn):
        t0 = time.perf_counter()
        out = fn()
        self.times[what].append(time.perf_counter() - t0)
        return out

    def step(self, events: torch.Tensor, image: Optional[torch.Tensor], window: Optional[torch.Tensor], k: int, j: int) -> list[tuple[int, torch.Tensor]]:
        """Feed grid j (and the frame if ``image`` is given); (frame index, prediction) pairs."""
        idx = j % k
        m, out = self.model, []
        if self.kind == "ramnet":
            def ev():
                self.state = m.update_events(events, self.state)
                return m.decode(self.state)
            out.append((k if image is not None else idx, self._timed("voxel", ev)))
            if image is not None:
                def im():
                    self.state = m.update_image(image, self.state)
                    return m.decode(self.state)
                out.append((0, self._timed("image", im)))
        elif self.kind == "e":
            def ev():
                pred, self.state = m.step(events, self.state)
                return pred
            out.append((idx, self._timed("voxel", ev)))
        elif self.kind == "ei":
            if image is not None:
                self.last_image = image
            last = self.last_image if self.last_image is not None else torch.zeros_like(events[:, :1])
            def ei():
                pred, self.state = m.step(torch.cat([events, last], dim=1), self.state)
                return pred
            out.append((idx, self._timed("image" if image is not None else "voxel", ei)))
        elif image is not None and self.kind == "i":
            def im():
                pred, self.state = m.step(image, self.state)
                return pred
            out.append((0, self._timed("image", im)))
        elif image is not None and self.kind == "ff":
            out.append((0, self._timed("image", lambda: m.predict(torch.cat([window, image], dim=1)))))
        return out


@torch.inference_mode()
def evaluate(
    models: dict[str, torch.nn.Module],
    root: Path,
    test_keys: list[str],
    *,
    frame_rates_hz: tuple[float, ...],
    warmup_grids: int,
    constant_depth_m: float,
    max_depth_m: float,
    depth_encoding: DepthEncoding = DepthEncoding(),
    device: str = "cpu",
    picks: tuple[tuple[str, int], ...] = (),
    progress: bool = True,
) -> dict[str, Any]:
    """Score every model on every test sequence at every frame rate.

    Returns ``per_index`` {rate: {model: {index: means}}} (means from
    :meth:`MetricAccumulator.mean`, incl. frame counts), ``constant`` {rate: means}, ``timing_ms``
    {model: {"voxel"/"image": median ms}} and ``qualitative``: for each pick (at the first rate) the
    event image, frame, ground truth (m) and every model's index-0 prediction (m).
    """
    dev = torch.device(device)
    runners = [_Runner(name, m.to(dev).eval()) for name, m in models.items()]
    need_window = any(r.kind == "ff" for r in runners)
    acc, const_acc = MetricAccumulator(), MetricAccumulator()
    qualitative: dict[tuple[str, int], dict[str, Any]] = {p: {"key": p[0], "grid": p[1], "predictions": {}} for p in picks}
    n_grids = {key: len(StreamDataset(root, key)) for key in test_keys}
    bar = tqdm(total=sum(n_grids.values()) * len(frame_rates_hz), desc="evaluate", unit="grid", dynamic_ncols=True, disable=not progress)
    for r_i, rate in enumerate(frame_rates_hz):
        for key in test_keys:
            ds = StreamDataset(root, key, frame_rate_hz=rate, depth_encoding=depth_encoding)
            k = ds.k
            label_t_us = ds.sequence.label_t_us
            window_grids = int(round(ds.sequence.label_rate_hz / TRAIN_FRAME_RATE_HZ))
            for runner in runners:
                runner.reset()
            for i in range(len(ds)):
                item = ds[i]
                j = i + 1
                has_image = bool(item["has_image"])
                events = item["events"][None].to(dev)
                image = item["image"][None].to(dev) if has_image else None
                window = None
                if need_window and has_image:  # the last 200 ms, as in training, at every test frame rate
                    grid = ds.sequence.voxel_grids(label_t_us[[max(j - window_grids, 0), j]], events.shape[1])[0]
                    window = torch.from_numpy(grid)[None].to(dev)
                scored = j > warmup_grids and j >= k
                gt_m = ds.sequence.depth(np.array([j]))[0, 0] if scored else None
                pick = qualitative.get((key, j)) if r_i == 0 and has_image else None
                for runner in runners:
                    for index, pred in runner.step(events, image, window, k, j):
                        if not scored:
                            continue
                        pred_m = depth_encoding.decode(pred[0, 0].float().cpu()).numpy()
                        acc.add((rate, runner.name, index), frame_metrics(pred_m, gt_m, max_depth_m))
                        if pick is not None and index == 0:
                            pick["predictions"][runner.name] = pred_m
                if scored:
                    const_acc.add((rate,), frame_metrics(np.full_like(gt_m, constant_depth_m), gt_m, max_depth_m))
                if pick is not None:
                    pick.update(events=item["events"].sum(0).numpy(), image=item["image"][0].numpy(), depth_m=gt_m)
                bar.update(1)
    bar.close()
    per_index: dict[float, dict[str, dict[int, dict[str, float]]]] = {rate: {} for rate in frame_rates_hz}
    for rate, name, index in acc.keys():
        per_index[rate].setdefault(name, {})[index] = acc.mean((rate, name, index))
    for rate in per_index:  # rates as given, models as given, indices ascending
        per_index[rate] = {n: dict(sorted(per_index[rate][n].items())) for n in models if n in per_index[rate]}
    timing = {r.name: {what: float(np.median(ts[2:] if len(ts) > 4 else ts) * 1e3) for what, ts in r.times.items()} for r in runners}
    return {
        "per_index": per_index,
        "constant": {rate: const_acc.mean((rate,)) for rate in frame_rates_hz if (rate,) in const_acc.keys()},
        "timing_ms": timing,
        "qualitative": [q for q in qualitative.values() if "depth_m" in q],
    }
