"""The run's report: ``results.json``, ``results.md``, ``per_frame.csv`` and the figures.

``results.md`` lays the tables out as the paper does (abs rel per frame index, Fig. 4b-c; mean absolute
depth error at 10/20/30 m cutoffs, Tab. III's layout; timings, Sec. V-D), puts the paper's EventScape
values beside ours where the paper gives them, and says for each of the paper's claims whether this
run supports it. Figures use matplotlib's Agg backend.
"""

import csv
import io
import json
import math
from pathlib import Path
from typing import Any, Optional

import numpy as np

from benchmark.errors import write_atomic
from benchmark.metrics import CUTOFFS_M, METRICS

__all__ = ["PAPER", "LABELS", "claims", "write_report", "RESULTS_NAME", "RESULTS_FORMAT"]

RESULTS_NAME = "results.json"
RESULTS_FORMAT = "benchmark-results/1"

LABELS = {"ramnet": "RAM Net", "e": "E", "i": "I", "ei": "E+I", "ei-ff": "E+I no rec.", "constant": "constant (train mean log depth)"}

#: the paper's EventScape numbers (Sec. V-A text; Fig. 4b itself has no printed values).
PAPER = {
    "abs_rel_index0": {"ramnet": 0.198, "ei": 0.216, "ei-ff": 0.211, "i": round(0.198 * 1.05, 3)},
    "index4_reduction_vs": {"e": 0.49, "ei": 0.38},
    "timing_ms_gpu": {"voxel": 3.08, "image": 3.14},
}
_DERIVED = {"i"}  # the paper gives I only as "5% higher" than RAM Net


def _fmt(v: Optional[float], digits: int = 3) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def _abs_rel(ev: dict[str, Any], rate: float, model: str, index: int) -> Optional[float]:
    return ev["per_index"].get(rate, {}).get(model, {}).get(index, {}).get("abs_rel")


def claims(ev: dict[str, Any], rate: float = 5.0) -> list[dict[str, Any]]:
    """The paper's claims (Sec. V-A) checked on this run; each with ``supported`` True/False/None (untestable)."""
    a = lambda m, i: _abs_rel(ev, rate, m, i)  # noqa: E731
    out = []
    r4, e4, ei4 = a("ramnet", 4), a("e", 4), a("ei", 4)
    if None not in (r4, e4, ei4):
        red_e, red_ei = 1 - r4 / e4, 1 - r4 / ei4
        out.append({"claim": "RAM Net below E and E+I at frame index 4 (paper: 49% and 38% lower abs rel)",
                    "ours": f"{red_e:.0%} lower than E, {red_ei:.0%} lower than E+I (RAM Net {r4:.3f}, E {e4:.3f}, E+I {ei4:.3f})",
                    "supported": bool(red_e > 0 and red_ei > 0)})
    else:
        out.append({"claim": "RAM Net below E and E+I at frame index 4", "ours": "not all three models evaluated", "supported": None})
    r0, i0 = a("ramnet", 0), a("i", 0)
    if None not in (r0, i0):
        rel = i0 / r0 - 1
        out.append({"claim": "I within a few percent of RAM Net at index 0 (paper: I 5% higher)",
                    "ours": f"I {rel:+.0%} vs RAM Net (I {i0:.3f}, RAM Net {r0:.3f}); 'a few percent' read as within 10%",
                    "supported": bool(abs(rel) <= 0.10)})
    else:
        out.append({"claim": "I within a few percent of RAM Net at index 0", "ours": "not evaluated", "supported": None})
    curve = ev["per_index"].get(rate, {}).get("ei", {})
    idx = sorted(i for i in curve if "abs_rel" in curve[i])
    if len(idx) >= 2:
        ys = [curve[i]["abs_rel"] for i in idx]
        slope = float(np.polyfit(idx, ys, 1)[0])
        out.append({"claim": "E+I error rises with frame index (events and the copied frame drift apart)",
                    "ours": f"abs rel {ys[0]:.3f} at index {idx[0]} -> {ys[-1]:.3f} at index {idx[-1]}, slope {slope:+.4f} per grid",
                    "supported": bool(slope > 0 and ys[-1] > ys[0])})
    else:
        out.append({"claim": "E+I error rises with frame index", "ours": "E+I not evaluated", "supported": None})
    f0, ei0 = a("ei-ff", 0), a("ei", 0)
    if None not in (f0, ei0, r0):
        out.append({"claim": "E+I no recurrence slightly better than E+I at index 0, RAM Net best (paper: 0.211 vs 0.216, RAM Net 0.198)",
                    "ours": f"E+I no rec. {f0:.3f}, E+I {ei0:.3f}, RAM Net {r0:.3f}",
                    "supported": bool(f0 < ei0 and r0 < f0)})
    else:
        out.append({"claim": "E+I no recurrence slightly better than E+I at index 0", "ours": "not all three evaluated", "supported": None})
    const = ev["constant"].get(rate, {}).get("abs_rel")
    beaten = {}
    for m, curve in ev["per_index"].get(rate, {}).items():
        if 0 in curve and const is not None:
            beaten[m] = curve[0]["abs_rel"] < const
    if beaten:
        out.append({"claim": "(this project's check) every model beats the constant prediction on abs rel at index 0",
                    "ours": ", ".join(f"{LABELS.get(m, m)} {'yes' if b else 'NO'}" for m, b in beaten.items()) + f" (constant {const:.3f})",
                    "supported": all(beaten.values())})
    return out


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
    """``per_frame.csv``: one row per frame rate, model and frame index."""
    cutoffs = [f"mae_{c:g}m" for c in CUTOFFS_M]
    cols = ["frame_rate_hz", "model", "frame_index", "frames", *METRICS, *cutoffs, *[f"frames_{c}" for c in cutoffs]]
    text = io.StringIO(newline="")
    w = csv.writer(text)
    w.writerow(cols)
    for rate, models in ev["per_index"].items():
        for model, curve in models.items():
            for index, m in curve.items():
                w.writerow([rate, model, index, *[m.get(c, "") for c in cols[3:]]])
        const = ev["constant"].get(rate)
        if const:
            w.writerow([rate, "constant", "all", *[const.get(c, "") for c in cols[3:]]])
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


def _markdown(results: dict[str, Any]) -> str:
    ev, prof = results["evaluation"], results["config"]["profile"]
    rates = list(ev["per_index"])
    models = results["config"]["models"]
    L = []
    L.append(f"# Benchmark results: profile `{prof['name']}`\n")
    L.append(f"Data: `{results['data']['root']}` (dataset.json sha256 `{results['data']['manifest_sha256'][:16]}…`), "
             f"{len(results['data']['splits']['train'])} train / {len(results['data']['splits']['val'])} val / {len(results['data']['splits']['test'])} test sequences, "
             f"{prof['data']['width']}x{prof['data']['height']} at {prof['data']['rate_hz']} Hz. "
             f"Models: base {prof['base_channels']} channels, {prof['num_encoders']} encoders; trained {prof['iterations']} iterations, "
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
    L.append("## Claims of the paper (Sec. V-A)\n")
    L.append("| claim | this run | supported |\n|---|---|---|")
    for c in results["claims"]:
        s = {True: "yes", False: "**no**", None: "untested"}[c["supported"]]
        L.append(f"| {c['claim']} | {c['ours']} | {s} |")
    L.append("")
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
    L.append("\nabs rel, sq rel, RMSE (m), RMSE log, SI log (100 sqrt(var of log ratio)), delta < 1.25^k (fraction), mean absolute error (m).\n")
    L.append(f"## Mean absolute depth error (m) at cutoffs, frame index 0, images at {rate0:g} Hz (layout of the paper's Tab. III)\n")
    L.append("| cutoff | " + " | ".join(LABELS[mo] for mo in models) + " | constant |")
    L.append("|---|" + "---:|" * (len(models) + 1))
    for c in CUTOFFS_M:
        key = f"mae_{c:g}m"
        vals = [ev["per_index"][rate0].get(mo, {}).get(0, {}).get(key) for mo in models] + [const.get(rate0, {}).get(key)]
        n = max((ev["per_index"][rate0].get(mo, {}).get(0, {}).get(f"frames_{key}", 0) for mo in models), default=0)
        L.append(f"| {c:g} m ({n} frames) | " + " | ".join(_fmt(v, 2) for v in vals) + " |")
    L.append("\nThe paper reports cutoff errors only for MVSEC (real data), not comparable here. A frame with no pixel under the cutoff is left out.\n")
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
    L.append("| model | parameters | iterations | best iteration (val loss) | s / iteration | samples (train / val) |\n|---|---:|---:|---:|---:|---:|")
    for mo in models:
        t = results["training"].get(mo, {})
        L.append(f"| {LABELS[mo]} | {t.get('parameters', 0):,} | {t.get('iterations')} | {t.get('best_iteration')} ({_fmt(t.get('best_val_loss'), 4)}) | "
                 f"{_fmt(t.get('seconds_per_iteration'), 2)} | {t.get('train_samples')} / {t.get('val_samples')} |")
    L.append("\nSelection: the checkpoint with the lowest loss on the town-5 validation area; scored on the town-5 test area.\n")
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
    results["claims"] = claims(ev)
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
