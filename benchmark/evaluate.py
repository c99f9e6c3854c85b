"""Streaming evaluation per frame index (paper Sec. V-A/B, Fig. 4b-c), recorded per block of each recording.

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

**What is scored** (:func:`scored`): a prediction of index n after grid j counts from the frame at
grid j - n, and is scored only past the warm-up (the first ``warmup_grids`` = 10 grids of a
recording, the two packages ``test.py`` skips) and only if that frame has arrived (j - n >= K;
frames come at grids K, 2K, ...). So every index is scored on predictions made after the same
number of grids since a real frame, and index K only where a frame came before the one it
precedes: at 1 Hz the first frame time (grid 25) gives index 0 but no index 25, whose state would
never have seen a frame. The constant prediction (the training set's mean log depth) is scored on
every grid once a frame has arrived.

Metrics (:mod:`benchmark.metrics`) compare the prediction with the label at the grid's time, in
metres, as grand means per (rate, model, index) and, for the intervals of :mod:`benchmark.intervals`,
per *unit* (:data:`UNIT_METRICS`): unit (key, b, motion) holds the predictions of recording ``key``
counted from frames at times in (b, b + 1] x ``block_s`` seconds (2 s: 10 frames at 5 Hz, 2 at 1 Hz;
the same stretch of driving at both rates, so a claim across rates is paired too) whose label finds
the ego car ``"moving"`` or ``"stopped"`` (:data:`MOTIONS`; a block where the car stops is two units).

**Conditions** of a scored frame: the weather preset of its recording (the render's
``weather.name``) and its motion: stopped when the ego car's speed at the time of the label it is
compared with is below :data:`scenes.config.STOPPED_M_S` either way (:func:`label_stopped`). The means at
index 0 (and the constant's) per preset and per motion (``conditions``) are pooled over the units
of each, so they add up to the grand means; one foggy recording where the car waits shows there
instead of only moving the means. :func:`merge_seeds` joins the evaluations of the training seeds.
Timing: ms per voxel-grid update and per image update, each including the decode after it,
measured in this loop (batch 1, full frame).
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

from eventsim.errors import FormatError
from eventsim.formats.render_zarr import RENDER_NAME, open_render, weather_preset
from ramnet.baselines import FeedForwardUNet, RecurrentUNet, RecurrentUNetState
from ramnet.datasets import StreamDataset, check_depth
from ramnet.execution import autocast, place_model
from ramnet.ramnet import RAMNet, RAMNetState
from ramnet.registry import model_name
from ramnet.representations import DepthEncoding
from scenes.config import stopped

from benchmark.metrics import MetricAccumulator, frame_metrics, valid_mask
from benchmark.profiles import TRAIN_FRAME_RATE_HZ  # E+I no recurrency always sees one grid of the last 200 ms

__all__ = ["evaluate", "merge_seeds", "scored", "unit_block", "label_stopped", "recording_conditions", "mean_log_depth",
           "qualitative_picks", "BLOCK_S", "UNIT_METRICS", "MOTIONS"]

log = logging.getLogger(__name__)

#: seconds of frame times per unit of the per-unit metrics (module docstring).
BLOCK_S = 2.0
#: the metrics recorded per unit: those the claims are read from (:data:`benchmark.claims.CLAIM_METRICS`).
UNIT_METRICS = ("abs_rel", "si_log", "abs_rel_med")
#: a unit's motion, by ``stopped`` (False, True): the ego car at or above / below STOPPED_M_S.
MOTIONS = ("moving", "stopped")


def scored(j: int, index: int, k: int, warmup_grids: int) -> bool:
    """Whether the prediction of frame index ``index`` after grid ``j`` (1-based) is scored: past the
    warm-up, and the frame it counts from (at grid j - index) has arrived (module docstring)."""
    return j > warmup_grids and j - index >= k


def unit_block(frame_grid: int, k: int, frame_rate_hz: float, block_s: float) -> int:
    """The block b of the frame at grid ``frame_grid`` (a multiple of k): its time lies in (b, b + 1] x block_s s."""
    per_block = max(int(round(block_s * frame_rate_hz)), 1)
    return (frame_grid // k - 1) // per_block


def label_stopped(label_t_us: np.ndarray, vehicle_t_us: np.ndarray, speed_m_s: np.ndarray, path: Path) -> np.ndarray:
    """Per label, whether the ego car is stopped (:func:`scenes.config.stopped`) at the label's time.

    Raises:
        FormatError: a label time is not one of the vehicle times (``path`` names the render).
    """
    rows = np.searchsorted(vehicle_t_us, label_t_us)
    found = rows < len(vehicle_t_us)
    found[found] = vehicle_t_us[rows[found]] == label_t_us[found]
    if not found.all():
        n = int(np.argmin(found))
        raise FormatError(f"{path}: label {n} (t = {int(label_t_us[n])} us) has no vehicle state at its time (docs/FORMAT.md); "
                          "render it again with `eventsim render`")
    return stopped(np.asarray(speed_m_s)[rows])


def recording_conditions(path: Path) -> tuple[str, np.ndarray]:
    """The weather preset of the render at ``path`` and, per label, whether the ego car is stopped (:func:`label_stopped`).

    Raises:
        FormatError: the render names no weather preset, or a label has no vehicle state.
    """
    group = open_render(path)
    preset = weather_preset(group.attrs)
    if preset is None:
        raise FormatError(f"{path}: no weather preset (attribute weather.name, docs/FORMAT.md); render it again with `eventsim render`")
    at_labels = label_stopped(np.asarray(group["label_t_us"][:], np.int64), np.asarray(group["vehicle/t_us"][:], np.int64),
                              group["vehicle/speed"][:], path)
    return preset, at_labels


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


def _add(acc: MetricAccumulator, unit_acc: MetricAccumulator, group: tuple, unit: tuple[str, int, str], metrics: dict[str, float]) -> None:
    """One scored frame: under ``group`` ((rate, model, index), or (rate,) for the constant), and under its unit."""
    acc.add(group, metrics)
    unit_acc.add((*group, unit), metrics)


def _unit_table(acc: MetricAccumulator, key: tuple, units: list[tuple[str, int, str]]) -> dict[str, list]:
    """Per unit of ``units``: the frame count and the means of :data:`UNIT_METRICS` (None without a frame)."""
    present = set(acc.keys())
    rows = [acc.mean((*key, u)) if (*key, u) in present else {} for u in units]
    out: dict[str, list] = {"frames": [int(r.get("frames", 0)) for r in rows]}
    for name in UNIT_METRICS:
        out[name] = [r.get(name) for r in rows]
    return out


def _condition_means(acc: MetricAccumulator, key: tuple, units: list[tuple[str, int, str]],
                     presets: dict[str, str]) -> dict[str, dict[str, dict[str, float]]]:
    """{"weather": {preset: means}, "motion": {motion: means}} of ``key``'s frames, pooled over the units of
    each condition (only those with a frame); each with ``frames_stopped``, how many of its frames are stopped."""
    present = set(acc.keys())
    held = [u for u in units if (*key, u) in present]
    condition_of = {"weather": lambda u: presets[u[0]], "motion": lambda u: u[2]}
    out: dict[str, dict[str, dict[str, float]]] = {}
    for kind, of in condition_of.items():
        out[kind] = {}
        for condition in sorted({of(u) for u in held}):
            members = [u for u in held if of(u) == condition]
            means = acc.pooled((*key, u) for u in members)
            means["frames_stopped"] = acc.pooled((*key, u) for u in members if u[2] == MOTIONS[1])["frames"]
            out[kind][condition] = means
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
    precision: str = "fp32",
    channels_last: bool = False,
    picks: tuple[tuple[str, int], ...] = (),
    block_s: float = BLOCK_S,
    progress: bool = True,
) -> dict[str, Any]:
    """Score every model on every test sequence at every frame rate.

    ``precision``, ``channels_last``: how the models run (:mod:`ramnet.execution`), as in training;
    metrics are computed in float32 either way.

    Returns:
        ``per_index`` {rate: {model: {index: means}}} (means from :meth:`MetricAccumulator.mean`, incl.
        frame counts), ``constant`` {rate: means}; per unit (module docstring): ``units`` [(key, block,
        motion)], ``block_s``, ``per_unit`` {rate: {model: {index: {"frames": [...], metric: [...]}}}} and
        ``constant_per_unit`` {rate: {...}}; per condition at index 0: ``conditions`` {rate: {model:
        {"weather": {preset: means}, "motion": {motion: means}}}} and ``constant_conditions`` {rate:
        {...}} (means with ``frames_stopped``), ``presets`` {key: preset}; ``grids_per_frame`` {rate: K};
        ``timing_ms`` {model: {"voxel"/"image": median ms}} and ``qualitative``: for each pick (at the
        first rate) the event image, frame, ground truth (m) and every model's index-0 prediction (m).

    Raises:
        FormatError: a test render names no weather preset, or a label has no vehicle state (:func:`recording_conditions`).
    """
    dev = torch.device(device)
    runners = [_Runner(name, place_model(m, dev, channels_last=channels_last).eval()) for name, m in models.items()]
    need_window = any(m.event_input == "window" for m in models.values())
    acc, unit_acc = MetricAccumulator(), MetricAccumulator()
    qualitative: dict[tuple[str, int], dict[str, Any]] = {p: {"key": p[0], "grid": p[1], "predictions": {}} for p in picks}
    grids_per_frame: dict[float, int] = {}
    n_grids = {key: len(StreamDataset(root, key)) for key in test_keys}
    recordings = {key: recording_conditions(Path(root) / key / RENDER_NAME) for key in test_keys}  # (preset, stopped per label)
    with tqdm(total=sum(n_grids.values()) * len(frame_rates_hz), desc="evaluate", unit="grid", dynamic_ncols=True,
              disable=not progress) as bar:  # closed on an error too, so its message starts a line
        for r_i, rate in enumerate(frame_rates_hz):
            for key in test_keys:
                ds = StreamDataset(root, key, frame_rate_hz=rate, depth_encoding=depth_encoding)
                k = grids_per_frame.setdefault(rate, ds.k)
                label_t_us = ds.sequence.label_t_us
                window_grids = int(round(ds.sequence.label_rate_hz / TRAIN_FRAME_RATE_HZ))
                stopped_at = recordings[key][1]
                # the block of the frame a prediction counts from, the motion at the label it is compared with (grid j's)
                unit = lambda frame_grid, j: (key, unit_block(frame_grid, k, rate, block_s), MOTIONS[int(stopped_at[j])])  # noqa: E731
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
                    frame_seen = scored(j, j % k, k, warmup_grids)  # past the warm-up, a frame has arrived
                    gt_m = ds.sequence.depth(np.array([j]))[0, 0] if frame_seen else None
                    pick = qualitative.get((key, j)) if r_i == 0 and has_image else None
                    arrival = _Arrival(events, image, window, j % k, k)
                    for runner in runners:
                        with autocast(dev, precision):
                            steps = runner.step(arrival)
                        for index, pred in steps:
                            if not scored(j, index, k, warmup_grids):
                                continue
                            pred_m = depth_encoding.decode(pred[0, 0].float().cpu()).numpy()
                            _add(acc, unit_acc, (rate, runner.name, index), unit(j - index, j), frame_metrics(pred_m, gt_m, max_depth_m))
                            if pick is not None and index == 0:
                                pick["predictions"][runner.name] = pred_m
                    if frame_seen:  # the constant, on the grids any model may be scored on
                        constant = np.full_like(gt_m, constant_depth_m)
                        _add(acc, unit_acc, (rate,), unit(j - j % k, j), frame_metrics(constant, gt_m, max_depth_m))
                    if pick is not None:
                        pick.update(events=item["events"].sum(0).numpy(), image=item["image"][0].numpy(), depth_m=gt_m)
                    bar.update(1)
    return {
        **_tables(acc, unit_acc, models, frame_rates_hz, {key: preset for key, (preset, _) in recordings.items()}),
        "block_s": block_s,
        "grids_per_frame": grids_per_frame,
        "timing_ms": {r.name: {what: float(np.median(ts[2:] if len(ts) > 4 else ts) * 1e3) for what, ts in r.times.items()}
                      for r in runners},
        "qualitative": [q for q in qualitative.values() if "depth_m" in q],
    }


def _tables(acc: MetricAccumulator, unit_acc: MetricAccumulator, models: dict[str, Any],
            frame_rates_hz: tuple[float, ...], presets: dict[str, str]) -> dict[str, Any]:
    """The grand means, per-unit and per-condition tables of :func:`evaluate` from its accumulators, keyed
    (rate, model, index) for the models and (rate,) for the constant, with the unit appended in ``unit_acc``."""
    units = sorted({key[-1] for key in unit_acc.keys()})
    per_index: dict[float, dict[str, dict[int, dict[str, float]]]] = {rate: {} for rate in frame_rates_hz}
    per_unit: dict[float, dict[str, dict[int, dict[str, list]]]] = {rate: {} for rate in frame_rates_hz}
    for rate, name, index in (g for g in acc.keys() if len(g) == 3):
        per_index[rate].setdefault(name, {})[index] = acc.mean((rate, name, index))
        per_unit[rate].setdefault(name, {})[index] = _unit_table(unit_acc, (rate, name, index), units)
    for rate in frame_rates_hz:  # rates as given, models as given, indices ascending
        per_index[rate] = {n: dict(sorted(per_index[rate][n].items())) for n in models if n in per_index[rate]}
        per_unit[rate] = {n: dict(sorted(per_unit[rate][n].items())) for n in models if n in per_unit[rate]}
    scored_rates = [rate for rate in frame_rates_hz if (rate,) in acc.keys()]
    conditions = {rate: {n: _condition_means(unit_acc, (rate, n, 0), units, presets) for n, curve in per_index[rate].items() if 0 in curve}
                  for rate in frame_rates_hz}
    return {"per_index": per_index, "constant": {rate: acc.mean((rate,)) for rate in scored_rates},
            "units": [list(u) for u in units], "per_unit": per_unit,
            "constant_per_unit": {rate: _unit_table(unit_acc, (rate,), units) for rate in scored_rates},
            "presets": presets, "conditions": conditions,
            "constant_conditions": {rate: _condition_means(unit_acc, (rate,), units, presets) for rate in scored_rates}}


def _mean_table(tables: list[dict[int, dict[str, float]]]) -> dict[int, dict[str, float]]:
    """{index: means} averaged over seeds; frame counts (``frames*``, the same in every seed: the same test frames) kept."""
    out = {}
    for index, first in tables[0].items():
        rows = [t[index] for t in tables if index in t]
        out[index] = {name: (value if name.startswith("frames") else float(np.mean([r[name] for r in rows if name in r])))
                      for name, value in first.items()}
    return out


def merge_seeds(evaluations: dict[int, dict[str, Any]]) -> dict[str, Any]:
    """The run's evaluation from one :func:`evaluate` per training seed (in training order).

    ``per_index`` holds the means over seeds (the tables, figures and CSV), ``per_seed`` {seed:
    {"per_index", "per_unit", "conditions"}} each seed's own, the intervals' and the condition tables'
    input; the constant prediction, units, presets, K and qualitative picks are the first seed's (the
    constant and the test frames do not depend on the seed), timings the median over seeds.

    Raises:
        ValueError: the seeds were not evaluated on the same units (a bug: same data, same protocol).
    """
    seeds = list(evaluations)
    first = evaluations[seeds[0]]
    if any(e["units"] != first["units"] for e in evaluations.values()):
        raise ValueError(f"seeds {seeds}: evaluated on different test units; evaluate every seed on the same test recordings")
    per_index = {rate: {model: _mean_table([e["per_index"][rate][model] for e in evaluations.values() if model in e["per_index"][rate]])
                        for model in curves} for rate, curves in first["per_index"].items()}
    timing = {name: {what: float(np.median([e["timing_ms"][name][what] for e in evaluations.values()])) for what in kinds}
              for name, kinds in first["timing_ms"].items()}
    return {
        "seeds": seeds,
        "per_index": per_index,
        "constant": first["constant"],
        "timing_ms": timing,
        "grids_per_frame": first["grids_per_frame"],
        "block_s": first["block_s"],
        "units": first["units"],
        "constant_per_unit": first["constant_per_unit"],
        "presets": first["presets"],
        "constant_conditions": first["constant_conditions"],
        "per_seed": {s: {"per_index": e["per_index"], "per_unit": e["per_unit"], "conditions": e["conditions"]}
                     for s, e in evaluations.items()},
        "qualitative": first["qualitative"],
    }
