"""The run's report: ``results.json``, ``results.md``, ``per_frame.csv`` and the figures.

``results.md`` lays the tables out as the paper does (abs rel per frame index, Fig. 4b-c; mean absolute
depth error at 10/20/30 m cutoffs, Tab. III's layout; timings, Sec. V-D), puts the paper's EventScape
values beside ours where the paper gives them, and checks every claim of Sec. V-A and V-B
(:mod:`benchmark.claims`): each claim's effect, its paired bootstrap interval over test recordings
(or blocks of them) and training seeds (:mod:`benchmark.intervals`), and a verdict, "supported",
"contradicted" or "inconclusive", read from the interval; the same on SI log and median-scaled abs
rel beside it. Right after the claims, the results per condition (:func:`_conditions_section`): each
model's abs rel and SI log at index 0 per weather preset and on moving and stopped frames, per
training seed, marked where worse than the constant prediction, and whether the test set is
balanced (:func:`balance`: a dataset keeps the draw it was generated with; the report only says
so). Other tables of means are means over the training seeds. Figures use matplotlib's Agg backend.

``results.json`` (format :data:`RESULTS_FORMAT`; ``/2`` since the seeds and intervals: ``training``
is {model: {seed: summary}}, ``evaluation`` holds ``per_seed`` and the per-unit metrics of
:func:`benchmark.evaluate.merge_seeds`, ``claims`` the checked claims, ``intervals`` how they were
drawn; ``/3`` since the conditions: units are (key, block, motion), ``evaluation`` holds
``presets``, ``constant_conditions`` and per seed ``conditions``, ``intervals`` the strata, and
``test_set`` is :func:`balance`'s).
"""

import csv
import io
import json
import math
from collections import Counter
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, Optional

import numpy as np

from scenes.config import PRESET_FAMILIES, STOPPED_M_S

from benchmark.claims import CLAIM_METRICS, LABELS, check_claims
from benchmark.errors import write_atomic
from benchmark.evaluate import MOTIONS
from benchmark.metrics import BAND_NAMES, CUTOFFS_M, METRICS

__all__ = ["PAPER", "LABELS", "write_report", "balance", "RESULTS_NAME", "RESULTS_FORMAT"]

RESULTS_NAME = "results.json"
RESULTS_FORMAT = "benchmark-results/3"

#: the paper's EventScape numbers (Sec. V-A text; Fig. 4b itself has no printed values).
PAPER = {
    "abs_rel_index0": {"ramnet": 0.198, "ei": 0.216, "ei-ff": 0.211, "i": round(0.198 * 1.05, 3)},
    "timing_ms_gpu": {"voxel": 3.08, "image": 3.14},
}
_DERIVED = {"i"}  # the paper gives I only as "5% higher" than RAM Net
_METRIC_NAMES = {"abs_rel": "abs rel", "si_log": "SI log", "abs_rel_med": "median-scaled abs rel"}
_FAMILY = {preset: family for family, pair in PRESET_FAMILIES.items() for preset in pair}
#: the metrics of the condition tables, with their digits.
_CONDITION_METRICS = (("abs_rel", 3), ("si_log", 1))


def _fmt(v: Optional[float], digits: int = 3) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def _pct(v: float) -> str:
    return f"{100 * v:+.1f}%"


def _region(region: list[float]) -> str:
    lo, hi = region
    return "> 0" if lo == 0 and math.isinf(hi) else (f"within ±{100 * hi:.0f}%" if lo == -hi else f"in ({_pct(lo)}, {_pct(hi)})")


def _verdict_cell(score: dict[str, Any], *, with_detail: bool) -> str:
    """``+9.1% [-3.0%, +20.2%]`` (and per-seed values, and what it was read from), then the verdict."""
    interval = score["interval"]
    text = _pct(score["effect"]) + (f" [{_pct(interval[0])}, {_pct(interval[1])}]" if interval else " (no interval)")
    if score["per_seed"]:
        text += "; seeds " + ", ".join(_pct(x) for x in score["per_seed"])
    if with_detail:
        text += f"; {score['detail']}"
    v = score["verdict"]
    return f"{text} | {'**contradicted**' if v == 'contradicted' else v}"


def _json_ready(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_ready(v) for v in obj]
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _csv_text(ev: dict[str, Any]) -> str:
    """``per_frame.csv``: one row per seed, frame rate, model and frame index; with several seeds the
    means over seeds first (seed ``mean``), then each seed's own rows."""
    partial = [*(f"mae_{c:g}m" for c in CUTOFFS_M), *BAND_NAMES]  # metrics a frame may lack, with their frame counts
    cols = ["seed", "frame_rate_hz", "model", "frame_index", "frames", *METRICS, *partial, *[f"frames_{c}" for c in partial]]
    tables = [(s, e["per_index"]) for s, e in ev["per_seed"].items()]
    if len(tables) > 1:
        tables.insert(0, ("mean", ev["per_index"]))
    text = io.StringIO(newline="")
    w = csv.writer(text)
    w.writerow(cols)
    for seed, per_index in tables:
        for rate, models in per_index.items():
            for model, curve in models.items():
                for index, m in curve.items():
                    w.writerow([seed, rate, model, index, *[m.get(c, "") for c in cols[4:]]])
            const = ev["constant"].get(rate)
            if const:
                w.writerow([seed, rate, "constant", "all", *[const.get(c, "") for c in cols[4:]]])
    return text.getvalue()


def _png(fig: Any) -> bytes:
    """The figure as PNG bytes, closed: the caller writes them whole or not at all."""
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    plt.close(fig)
    return buffer.getvalue()


def _curve_figure(ev: dict[str, Any], rate: float, title: str) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    for model, curve in ev["per_index"].get(rate, {}).items():
        xs = sorted(curve)
        ys = [curve[x]["abs_rel"] for x in xs]
        style = "o" if len(xs) == 1 else "o-"
        ax.plot(xs, ys, style, label=LABELS.get(model, model), markersize=4)
    const = ev["constant"].get(rate, {}).get("abs_rel")
    if const is not None:
        ax.axhline(const, color="gray", linestyle="--", label=LABELS["constant"])
    ax.set_xlabel("frame index (voxel grids since the last frame)")
    ax.set_ylabel("abs rel")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _png(fig)


def _qualitative_figure(qualitative: list[dict[str, Any]], models: list[str], max_depth_m: float) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = ["events", "image", "ground truth", *[LABELS.get(m, m) for m in models]]
    rows = max(len(qualitative), 1)
    fig, axes = plt.subplots(rows, len(cols), figsize=(2.2 * len(cols), 1.4 * rows + 0.4), dpi=120, squeeze=False)
    for r, q in enumerate(qualitative):
        gt = q["depth_m"]
        lo, hi = 2.0, max_depth_m

        def depth_img(d):
            return np.log(np.clip(d, lo, hi))

        ev = q["events"]
        lim = max(float(np.abs(ev).max()), 1e-6)
        panels = [(ev, dict(cmap="bwr", vmin=-lim, vmax=lim)), (q["image"], dict(cmap="gray", vmin=0, vmax=1)),
                  (depth_img(gt), dict(cmap="magma_r", vmin=np.log(lo), vmax=np.log(hi)))]
        panels += [(depth_img(q["predictions"][m]) if m in q["predictions"] else np.zeros_like(gt), dict(cmap="magma_r", vmin=np.log(lo), vmax=np.log(hi))) for m in models]
        for c, (img, kw) in enumerate(panels):
            ax = axes[r][c]
            ax.imshow(img, **kw)
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(cols[c], fontsize=8)
        axes[r][0].set_ylabel(f"{q['key']}\ngrid {q['grid']}", fontsize=6)
    fig.suptitle("test frames: predictions right after the frame (log depth, 2 m to max depth; the sky reads max depth)", fontsize=8)
    fig.tight_layout()
    return _png(fig)


def _claims_section(checked: list[dict[str, Any]], intervals: dict[str, Any]) -> list[str]:
    """The claims table (abs rel, then the scale-free verdicts), how intervals and verdicts are read, each effect's definition."""
    L = ["## Claims of the paper (Sec. V-A, V-B)\n",
         f"Intervals: {intervals['description']} A verdict is read from the interval of the claim's effect: **supported** when it lies "
         "inside the values that agree with the paper (for a direction, > 0), **contradicted** when it lies wholly outside them (the "
         "opposite direction), **inconclusive** when it straddles the edge; untested where the run lacks a model or frame index. "
         "The verdict column is abs rel's (the paper's metric); SI log and median-scaled abs rel, blind to the overall scale, say "
         "whether the layout agrees where the scale does not. Effects in percent: definitions below the table.\n",
         "| | claim | paper | abs rel: effect [interval] | verdict | " + " | ".join(f"{_METRIC_NAMES[m]} | verdict" for m in CLAIM_METRICS[1:]) + " |",
         "|---|---|---|---|---|" + "---|---|" * (len(CLAIM_METRICS) - 1)]
    for c in checked:
        head = f"| {c['id']} ({c['section']}) | {c['claim']} | {c['paper']} | "
        if not c["metrics"]:
            L.append(head + "untested: the run lacks a model or frame index it needs | untested |" + " – | – |" * (len(CLAIM_METRICS) - 1))
            continue
        cells = [_verdict_cell(c["metrics"][m], with_detail=m == CLAIM_METRICS[0]) for m in CLAIM_METRICS]
        L.append(head + " | ".join(cells) + " |")
    L.append("\nEffects (m(X, n): the metric of model X at frame index n; K: grids per frame, 5 at 5 Hz and 25 at 1 Hz; "
             "reduction of X against Y = 1 - m(X, n) / m(Y, n); relative change = m(X) / m(Y) - 1; relative trend = the least-squares "
             "slope over the indices times their span, over the mean there; benchmark/claims.py):\n")
    for c in checked:
        L.append(f"- **{c['id']}** {c['effect_definition']}; agrees with the paper when {_region(c['region'])}.")
    L.append("")
    return L


def _counts(counter: Counter) -> str:
    return ", ".join(f"{name} {n}" for name, n in counter.items())


def balance(presets: dict[str, str], units: Iterable[Sequence]) -> dict[str, Any]:
    """How evenly the test recordings (``presets``: key -> weather preset) cover the conditions.

    Returns:
        ``presets`` and ``families`` (:data:`scenes.config.PRESET_FAMILIES`): recordings per preset and
        per family, zeros included (a preset outside them is its own family); ``stopped_throughout``:
        the recordings none of whose ``units`` (key, block, motion) is moving; ``unbalanced``: one
        sentence per finding (counts of presets or of families that differ by more than one, a
        recording stopped throughout), empty for a balanced set.
    """
    per_preset = Counter(dict.fromkeys(_FAMILY, 0))
    per_preset.update(presets.values())
    per_family = Counter(dict.fromkeys(PRESET_FAMILIES, 0))
    per_family.update(_FAMILY.get(p, p) for p in presets.values())
    units = list(units)
    moving = {u[0] for u in units if u[2] == MOTIONS[0]}
    still = sorted({u[0] for u in units} - moving)
    findings = [f"the {what}' counts differ by more than one ({_counts(counter)})"
                for what, counter in (("presets", per_preset), ("families", per_family))
                if max(counter.values()) - min(counter.values()) > 1]
    findings += [f"the ego car is stopped throughout {key} ({presets[key]})" for key in still]
    return {"presets": dict(per_preset), "families": dict(per_family), "stopped_throughout": still, "unbalanced": findings}


def _balance_line(test_set: dict[str, Any]) -> str:
    n = sum(test_set["presets"].values())
    counts = (f"{n} test recording(s); per preset: {_counts(Counter(test_set['presets']))}; "
              f"per family: {_counts(Counter(test_set['families']))}")
    if not test_set["unbalanced"]:
        return f"Test set: {counts}: balanced (counts within one of each other, no recording stopped throughout).\n"
    return (f"**Unbalanced test set**: {'; '.join(test_set['unbalanced'])}. The dataset keeps the draw it was generated with; "
            f"the rows below show what each condition weighs in the means ({counts}).\n")


def _seed_cells(cells: list[Optional[dict[str, float]]], constant: Optional[float], metric: str, digits: int) -> str:
    """Each seed's value, bold where worse (higher) than the constant's; – where the seed has no frame there."""
    out = []
    for cell in cells:
        v = None if cell is None else cell.get(metric)
        worse = v is not None and constant is not None and v > constant
        out.append(f"**{_fmt(v, digits)}**" if worse else _fmt(v, digits))
    return " / ".join(out)


def _condition_rows(constant: dict[str, dict[str, Any]]) -> list[tuple[str, str]]:
    """(kind, condition) in report order: the presets as PRESET_FAMILIES lists them (others after), then moving, stopped."""
    order = {p: i for i, p in enumerate(_FAMILY)}
    presets = sorted(constant.get("weather", {}), key=lambda p: (order.get(p, len(order)), p))
    return [("weather", p) for p in presets] + [("motion", m) for m in MOTIONS if m in constant.get("motion", {})]


def _conditions_section(ev: dict[str, Any], models: list[str], test_set: dict[str, Any]) -> list[str]:
    """Per weather preset and per moving / stopped: recordings, index-0 frames, stopped share, the constant, each model per seed."""
    seeds = list(ev["per_seed"])
    recordings = Counter(("weather", p) for p in ev["presets"].values())
    recordings.update(("motion", motion) for _, motion in {(u[0], u[2]) for u in ev["units"]})
    L = ["## Results per condition (frame index 0)\n", _balance_line(test_set),
         f"Each model's error right after a frame (index 0) on the frames of each weather preset, and on the frames where the ego "
         f"car moves or is stopped (below {STOPPED_M_S:g} m/s at the label's time); the constant prediction on every scored grid of "
         f"the condition. Seed{'s' if len(seeds) > 1 else ''} {' / '.join(map(str, seeds))}; **bold**: worse than the constant. "
         "Frames: index 0's, and the share of them stopped.\n"]
    for rate, constant in ev["constant_conditions"].items():
        for metric, digits in _CONDITION_METRICS:
            L.append(f"### {_METRIC_NAMES[metric]} per condition, images at {rate:g} Hz\n")
            L.append("| condition | recordings | frames | stopped | constant | " + " | ".join(LABELS[m] for m in models) + " |")
            L.append("|---|---:|---:|---:|---:|" + "---:|" * len(models))
            for kind, condition in _condition_rows(constant):
                cells = {m: [ev["per_seed"][s]["conditions"].get(rate, {}).get(m, {}).get(kind, {}).get(condition) for s in seeds]
                         for m in models}
                held = [c for row in cells.values() for c in row if c]
                frames = max((c["frames"] for c in held), default=0)
                stopped = max((c["frames_stopped"] for c in held), default=0)
                const = constant[kind][condition].get(metric)
                L.append(f"| {condition} | {recordings[kind, condition]} | {frames} | {f'{stopped / frames:.0%}' if frames else '–'} | "
                         f"{_fmt(const, digits)} | " + " | ".join(_seed_cells(cells[m], const, metric, digits) for m in models) + " |")
            L.append("")
    return L


def _markdown(results: dict[str, Any]) -> str:
    ev, prof = results["evaluation"], results["config"]["profile"]
    rates = list(ev["per_index"])
    models = results["config"]["models"]
    L = []
    L.append(f"# Benchmark results: profile `{prof['name']}`\n")
    L.append(f"Data: `{results['data']['root']}` (dataset.json sha256 `{results['data']['manifest_sha256'][:16]}…`), "
             f"{len(results['data']['splits']['train'])} train / {len(results['data']['splits']['val'])} val / {len(results['data']['splits']['test'])} test sequences, "
             f"{prof['data']['width']}x{prof['data']['height']} at {prof['data']['rate_hz']} Hz. "
             f"Models: base {prof['base_channels']} channels, {prof['num_encoders']} encoders; trained {prof['iterations']} iterations "
             f"with seed(s) {', '.join(map(str, ev['seeds']))}, "
             f"batch {prof['batch_size']}, crops {prof['crop'][0]}x{prof['crop'][1]}, Adam {prof['lr']:g}, samples of {prof['sequence_length']} packages, "
             f"SI loss lambda {prof['si_lambda']:g}{' (the paper: 1)' if prof['si_lambda'] != 1.0 else ''}.\n")
    if prof.get("notes"):
        L.append(f"Profile: {prof['notes']}\n")
    m = results["machine"]
    L.append(f"Machine: {m['cpu']} ({m['cpus']} CPUs), {m.get('gpu') or 'no GPU'}; load average {m['load_start']} at start, {m.get('load_end')} at end; "
             f"wall time {results['wall_seconds'] / 60:.1f} min (data {results['stages']['data_s'] / 60:.1f}, training {results['stages']['train_s'] / 60:.1f}, "
             f"evaluation {results['stages']['eval_s'] / 60:.1f}).\n")
    L.append("Metrics in metres on pixels with ground truth below the max depth (sky excluded), per frame then averaged over frames; "
             "standard definitions (see benchmark/metrics.py for the released code's quirks). The paper's values are EventScape (CARLA) "
             "numbers from a full-size model: they are a reference for the shape of the results, not a target for this data.\n")
    L += _claims_section(results["claims"], results["intervals"])
    L += _conditions_section(ev, models, results["test_set"])
    const = ev["constant"]
    for n, rate in enumerate(rates):
        fig = "4b" if rate == 5.0 else ("4c" if rate == 1.0 else "")
        idx = sorted({i for c in ev["per_index"][rate].values() for i in c})
        if len(idx) > 12:
            keep = {0, 1, 2, 5, 10, 15, 20, idx[-2], idx[-1]}
            idx = [i for i in idx if i in keep]
        L.append(f"## abs rel per frame index, images at {rate:g} Hz, events at 25 Hz (Fig. {fig})\n")
        paper_col = rate == 5.0
        L.append("| model | " + " | ".join(f"idx {i}" for i in idx) + (" | paper idx 0 |" if paper_col else " |"))
        L.append("|---|" + "---:|" * len(idx) + ("---:|" if paper_col else ""))
        for model in models:
            curve = ev["per_index"][rate].get(model, {})
            row = [_fmt(curve.get(i, {}).get("abs_rel")) for i in idx]
            p = PAPER["abs_rel_index0"].get(model)
            pcol = [f"{p:.3f}{' (5% above RAM Net, text)' if model in _DERIVED else ''}" if p else "–"] if paper_col else []
            L.append(f"| {LABELS[model]} | " + " | ".join(row + pcol) + " |")
        if rate in const:
            L.append(f"| {LABELS['constant']} | " + " | ".join(_fmt(const[rate]['abs_rel']) for _ in idx) + (" | – |" if paper_col else " |"))
        frames = {i: max((c.get(i, {}).get("frames", 0) for c in ev["per_index"][rate].values()), default=0) for i in idx}
        L.append(f"\nFrames per index: {', '.join(f'{i}: {f}' for i, f in frames.items())}. All indices in per_frame.csv.\n")
    rate0 = rates[0] if rates else 5.0
    L.append(f"## Standard metrics at frame index 0 (right after a frame), images at {rate0:g} Hz\n")
    L.append("| model | " + " | ".join(METRICS) + " |")
    L.append("|---|" + "---:|" * len(METRICS))
    rows = [(LABELS[mo], ev["per_index"][rate0].get(mo, {}).get(0, {})) for mo in models] + [(LABELS["constant"], const.get(rate0, {}))]
    for label, vals in rows:
        L.append(f"| {label} | " + " | ".join(_fmt(vals.get(k)) for k in METRICS) + " |")
    L.append("\nabs rel, sq rel, RMSE (m), RMSE log, SI log (100 sqrt(var of log ratio)), delta < 1.25^k (fraction), mean absolute error (m), "
             "median-scaled abs rel (the layout), scale = median(prediction) / median(truth) per frame (above 1: too far).\n")
    L.append(f"## Mean absolute depth error (m) at cutoffs, frame index 0, images at {rate0:g} Hz (layout of the paper's Tab. III)\n")
    L.append("| cutoff | " + " | ".join(LABELS[mo] for mo in models) + " | constant |")
    L.append("|---|" + "---:|" * (len(models) + 1))
    for c in CUTOFFS_M:
        key = f"mae_{c:g}m"
        vals = [ev["per_index"][rate0].get(mo, {}).get(0, {}).get(key) for mo in models] + [const.get(rate0, {}).get(key)]
        n = max((ev["per_index"][rate0].get(mo, {}).get(0, {}).get(f"frames_{key}", 0) for mo in models), default=0)
        L.append(f"| {c:g} m ({n} frames) | " + " | ".join(_fmt(v, 2) for v in vals) + " |")
    L.append("\nThe paper reports cutoff errors only for MVSEC (real data), not comparable here. A frame with no pixel under the cutoff is left out.\n")
    L.append(f"## abs rel by band of true depth, frame index 0, images at {rate0:g} Hz\n")
    L.append("| true depth | " + " | ".join(LABELS[mo] for mo in models) + " | constant |")
    L.append("|---|" + "---:|" * (len(models) + 1))
    for key in BAND_NAMES:
        vals = [ev["per_index"][rate0].get(mo, {}).get(0, {}).get(key) for mo in models] + [const.get(rate0, {}).get(key)]
        n = max((ev["per_index"][rate0].get(mo, {}).get(0, {}).get(f"frames_{key}", 0) for mo in models), default=0)
        band = key.removeprefix("abs_rel_").replace("m-max", " m to the max depth").replace("m", " m")
        L.append(f"| {band} ({n} frames) | " + " | ".join(_fmt(v) for v in vals) + " |")
    L.append("\nEach frame's abs rel over its pixels in the band, averaged over the frames with any.\n")
    L.append("## Timing (Sec. V-D): ms per update, including the decode after it\n")
    dev = results["config"]["device"]
    L.append(f"Measured during evaluation: batch 1, full {prof['data']['width']}x{prof['data']['height']} frames, {dev}, {results['config']['threads']} thread(s), base {prof['base_channels']}. "
             "The paper: Quadro RTX 8000 GPU, 256x512, base 32.\n")
    L.append("| model | voxel grid | image | paper voxel | paper image |\n|---|---:|---:|---:|---:|")
    for mo in models:
        t = ev["timing_ms"].get(mo, {})
        paper = PAPER["timing_ms_gpu"] if mo == "ramnet" else {}
        L.append(f"| {LABELS[mo]} | {_fmt(t.get('voxel'), 2)} | {_fmt(t.get('image'), 2)} | {_fmt(paper.get('voxel'), 2)} | {_fmt(paper.get('image'), 2)} |")
    L.append("\n## Training\n")
    L.append("| model | seed | parameters | iterations | best iteration (its validation score) | s / iteration | samples (train / val) |\n"
             "|---|---:|---:|---:|---:|---:|---:|")
    for mo in models:
        for seed, t in results["training"].get(mo, {}).items():
            L.append(f"| {LABELS[mo]} | {seed} | {t.get('parameters', 0):,} | {t.get('iterations')} | {t.get('best_iteration')} "
                     f"({_fmt(t.get('best_val', t.get('best_val_loss')), 4)}) | {_fmt(t.get('seconds_per_iteration'), 2)} | {t.get('train_samples')} / {t.get('val_samples')} |")
    selection = "abs rel" if prof.get("select_on") == "abs_rel" else "loss"
    L.append(f"\nSelection: the checkpoint with the lowest {selection} on the town-5 validation area (the value in brackets); "
             "scored on the town-5 test area.\n")
    L.append("Figures: fig4b.png, fig4c.png (abs rel per frame index), qualitative.png (events, frame, ground truth, predictions).\n")
    return "\n".join(L) + "\n"


def write_report(run_dir: Path, results: dict[str, Any]) -> dict[str, Path]:
    """Write every report file into ``run_dir``; ``results`` holds config, data, machine, training, evaluation.

    Each file is written whole or not at all (a full disk leaves the previous one).

    Raises:
        WriteError: a file could not be written; the message names it and the fix.
    """
    run_dir = Path(run_dir)
    ev = results["evaluation"]
    qualitative = ev.pop("qualitative", [])
    results["claims"], resampling = check_claims(ev)
    results["intervals"] = resampling.to_dict()
    results["test_set"] = balance(ev["presets"], ev["units"])
    contents = {RESULTS_NAME: (json.dumps(_json_ready(results), indent=1) + "\n").encode(),
                "results.md": _markdown(results).encode(), "per_frame.csv": _csv_text(ev).encode()}
    rates = list(ev["per_index"])
    for name, rate, title in (("fig4b.png", 5.0, "images 5 Hz, events 25 Hz (Fig. 4b)"), ("fig4c.png", 1.0, "images 1 Hz, events 25 Hz (Fig. 4c)")):
        if rate in rates:
            contents[name] = _curve_figure(ev, rate, title)
    contents["qualitative.png"] = _qualitative_figure(qualitative, results["config"]["models"], results["config"]["max_depth_m"])
    paths = {name: run_dir / name for name in contents}
    for name, data in contents.items():
        write_atomic(paths[name], data)
    return paths
