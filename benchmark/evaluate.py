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

A model is fed by its registry name (:func:`ramnet.registry.model_name`), one function per item above
in the table ``_UPDATES``; each returns the model's updates on the new grid (and frame), which the
loop times and scores.

Metrics (:mod:`benchmark.metrics`) compare the prediction with the label at the grid's time, in metres.
The first ``warmup_grids`` grids of a recording (10 = the two packages ``test.py`` skips) and every grid
before the first frame are run but not scored. A constant prediction (the training set's mean log
depth) is scored on the same frames. Timing: ms per voxel-grid update and per image update, each
including the decode after it, measured in this loop (batch 1, full frame).
"""

import logging
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple, Optional

import numpy as np
import torch
from torch import Tensor
from tqdm import tqdm

from eventsim.formats.render_zarr import RENDER_NAME, open_render
from ramnet.baselines import FeedForwardUNet, RecurrentUNet, RecurrentUNetState
from ramnet.datasets import StreamDataset, check_depth
from ramnet.ramnet import RAMNet, RAMNetState
from ramnet.registry import model_name
from ramnet.representations import DepthEncoding

from benchmark.metrics import MetricAccumulator, frame_metrics, valid_mask
from benchmark.profiles import TRAIN_FRAME_RATE_HZ  # E+I no recurrency always sees one grid of the last 200 ms

__all__ = ["evaluate", "mean_log_depth", "qualitative_picks"]

log = logging.getLogger(__name__)


def mean_log_depth(root: Path, keys: list[str], max_depth_m: float, *, label_stride: int = 5) -> float:
    """Mean of ln(depth) over the valid pixels of every ``label_stride``-th label of ``keys``.

    Raises:
        FormatError: a label holds NaN or Inf (:func:`ramnet.datasets.check_depth`).
    """
    total, count = 0.0, 0
    for key in keys:
        path = Path(root) / key / RENDER_NAME
        depth = open_render(path)["depth"]
        for i in range(0, depth.shape[0], label_stride):
            d = check_depth(np.asarray(depth[i : i + 1], np.float64), path, np.array([i]))[0]
            m = valid_mask(d, max_depth_m)
            total += float(np.log(d[m]).sum())
            count += int(m.sum())
    if count == 0:
        raise ValueError(f"no valid depth pixel in the training labels of {keys}")
    return total / count


def qualitative_picks(root: Path, keys: list[str], frame_rate_hz: float, warmup_grids: int, n: int) -> list[tuple[str, int]]:
    """``n`` (key, grid j) frame times spread over the test sequences, for the qualitative figure.

    K (grids per frame) comes from each sequence's label rate and ``frame_rate_hz``.
    """
    candidates = []
    for key in keys:
        ds = StreamDataset(root, key, frame_rate_hz=frame_rate_hz)
        frames = [j for j in range(ds.k, len(ds) + 1, ds.k) if j > warmup_grids]
        candidates.append(frames)
    picks: list[tuple[str, int]] = []
    for round_ in range(n):
        for key, frames in zip(keys, candidates):
            if len(picks) < n and frames:
                picks.append((key, frames[(round_ * 7 + len(frames) // 2) % len(frames)]))
    return picks


class _Arrival(NamedTuple):
    """What reaches the models with grid j: the grid (1, B, H, W); the frame (1, 1, H, W) when one
    arrives with it; with a frame, the last 200 ms as one grid if a model reads it (``window``)."""

    events: Tensor
    image: Optional[Tensor]
    window: Optional[Tensor]
    index: int  # j mod K: the grids seen since the last frame
    k: int  # grids per frame


#: one timed update: ("voxel" or "image", frame index, state -> (prediction, new state)).
_Update = tuple[str, int, Callable[[Any], tuple[Tensor, Any]]]


def _ramnet_updates(m: RAMNet, x: _Arrival) -> list[_Update]:
    """After every grid (the grid at a frame time is index K), then after the frame (index 0)."""

    def on_grid(state: Optional[RAMNetState]) -> tuple[Tensor, RAMNetState]:
        state = m.update_events(x.events, state)
        return m.decode(state), state

    def on_frame(state: RAMNetState) -> tuple[Tensor, RAMNetState]:
        state = m.update_image(x.image, state)
        return m.decode(state), state

    if x.image is None:
        return [("voxel", x.index, on_grid)]
    return [("voxel", x.k, on_grid), ("image", 0, on_frame)]


def _e_updates(m: RecurrentUNet, x: _Arrival) -> list[_Update]:
    """After every grid; the grid at a frame time is index 0 ("the most recent voxel grid")."""
    return [("voxel", x.index, lambda state: m.step(x.events, state))]


def _ei_updates(m: RecurrentUNet, x: _Arrival) -> list[_Update]:
    """After every grid stacked with the last frame seen (zeros before the first); a new frame is
    stacked with its own grid (index 0) and makes the update an image update."""

    def on_grid(state: Optional[RecurrentUNetState]) -> tuple[Tensor, RecurrentUNetState]:
        lstm, last = state if state is not None else RecurrentUNetState()
        if x.image is not None:
            last = x.image
        elif last is None:
            last = torch.zeros_like(x.events[:, :1])
        prediction, lstm = m.step(torch.cat([x.events, last], dim=1), lstm)
        return prediction, RecurrentUNetState(lstm, last)

    return [("image" if x.image is not None else "voxel", x.index, on_grid)]


def _i_updates(m: RecurrentUNet, x: _Arrival) -> list[_Update]:
    """Once per frame (index 0)."""
    return [] if x.image is None else [("image", 0, lambda state: m.step(x.image, state))]


def _ei_ff_updates(m: FeedForwardUNet, x: _Arrival) -> list[_Update]:
    """Once per frame (index 0), on the last 200 ms as one grid stacked with the frame; no state."""
    return [] if x.image is None else [("image", 0, lambda state: (m.predict(torch.cat([x.window, x.image], dim=1)), None))]


#: registry name -> the updates a model makes on an arrival (the list in the module docstring).
_UPDATES: dict[str, Callable[[Any, _Arrival], list[_Update]]] = {
    "ramnet": _ramnet_updates,
    "e": _e_updates,
    "i": _i_updates,
    "ei": _ei_updates,
    "ei-ff": _ei_ff_updates,
}


class _Runner:
    """One model in the stream: its state, what it predicts at each arrival, and the time each update takes."""

    def __init__(self, name: str, model: torch.nn.Module) -> None:
        registered = model_name(model)
        if registered not in _UPDATES:
            raise ValueError(f"model {name!r} ({registered!r}): no streaming protocol; add one to benchmark.evaluate._UPDATES")
        self.name, self.model, self.updates = name, model, _UPDATES[registered]
        self.times: dict[str, list[float]] = defaultdict(list)
        self.reset()

    def reset(self) -> None:
        self.state: Any = None

    def step(self, arrival: _Arrival) -> list[tuple[int, Tensor]]:
        """Feed one arrival; (frame index, prediction) pairs. Each update is timed with its decode."""
        out = []
        for what, index, update in self.updates(self.model, arrival):
            t0 = time.perf_counter()
            prediction, self.state = update(self.state)
            self.times[what].append(time.perf_counter() - t0)
            out.append((index, prediction))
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
    need_window = any(m.event_input == "window" for m in models.values())
    acc, const_acc = MetricAccumulator(), MetricAccumulator()
    qualitative: dict[tuple[str, int], dict[str, Any]] = {p: {"key": p[0], "grid": p[1], "predictions": {}} for p in picks}
    n_grids = {key: len(StreamDataset(root, key)) for key in test_keys}
    with tqdm(total=sum(n_grids.values()) * len(frame_rates_hz), desc="evaluate", unit="grid", dynamic_ncols=True,
              disable=not progress) as bar:  # closed on an error too, so its message starts a line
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
                    arrival = _Arrival(events, image, window, j % k, k)
                    for runner in runners:
                        for index, pred in runner.step(arrival):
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
