"""Issue 22's learning curves: one model trained on a profile's data for several times its iterations,
scored on the validation recordings along the way (docs/benchmark/diagnosis.md).

Usage:
    .venv/bin/python perf/learning_curves.py --data benchmark-data/quick --model i --iterations 1200 --every 100 --out curves/i.jsonl
    .venv/bin/python perf/learning_curves.py ... --set start_at_mean_depth=true --set si_lambda=0.25 --set lr_halve_every=600
    .venv/bin/python perf/learning_curves.py --summary curves/*.jsonl     # the table of docs/benchmark/diagnosis.md

The model trains exactly as ``benchmark run`` trains it (:func:`benchmark.train.train_model`, the
profile's settings with ``--set`` overrides and ``--iterations``), stopped every ``--every``
iterations as if interrupted and resumed from its ``last.pt`` (the same weights as an uninterrupted
run: tests/test_benchmark_train.py). At each stop the weights (the prediction's offset calibrated as
the run's validation calibrates it, where the profile says: ``benchmark.train.calibrated``) are streamed over the **validation**
recordings as the test recordings are in the report (:func:`benchmark.evaluate.evaluate`, frames at
5 Hz), never over the test ones: issue 22 chooses the recipe on validation data alone. Each line of
``--out`` (JSON) holds the iteration, the mean training loss since the previous line, the selection's
validation loss, and at frame index 0 abs rel, SI log, median-scaled abs rel (the layout), the scale
(median prediction over median truth), delta < 1.25 and abs rel per band of true depth, for the
model and the constant prediction, pooled and per weather preset and motion (the evaluation's
``conditions``). A PNG of the
curves is written beside ``--out``.

``--summary`` reads such files and prints, per run, abs rel and the scale at every checkpoint and
what each selection rule would have chosen, scored **leave one validation recording out**: the
checkpoint is chosen on the other recordings (by the lowest validation loss, which the loss of every
recording's samples gives alike, or by their abs rel) and scored on the one left out, for each in
turn; the mean over recordings says how well a rule's choice carries to recordings it did not see.
"""

import argparse
import json
import time
from pathlib import Path

import torch

from benchmark.evaluate import evaluate, mean_log_depth
from benchmark.metrics import BAND_NAMES
from benchmark.profiles import get_profile
from benchmark.train import LAST_NAME, build, calibrated, model_dir, offset_samples, train_model
from eventsim.formats.manifest import load_manifest
from ramnet.checkpoint import load_state
from ramnet.datasets import sequence_keys

METRICS = ("abs_rel", "si_log", "abs_rel_med", "scale", "delta1")
RATE_HZ = 5.0


def _setting(text: str) -> tuple[str, object]:
    """``name=value`` with value read as JSON (true, 0.25, null), else as a string."""
    name, _, value = text.partition("=")
    try:
        return name, json.loads(value)
    except json.JSONDecodeError:
        return name, value


def _scores(cell: dict) -> dict:
    return {m: cell.get(m) for m in (*METRICS, *BAND_NAMES, "frames")}


def _validation_scores(model: torch.nn.Module, name: str, data: Path, keys: list[str], profile, constant_m: float,
                       max_depth_m: float) -> dict:
    """Index-0 scores of ``model`` and of the constant on the validation recordings ``keys``."""
    ev = evaluate({name: model}, data, keys, frame_rates_hz=(RATE_HZ,), warmup_grids=profile.warmup_grids,
                  constant_depth_m=constant_m, max_depth_m=max_depth_m, progress=False)
    out = {"model": _scores(ev["per_index"][RATE_HZ][name][0]), "constant": _scores(ev["constant"][RATE_HZ])}
    out["conditions"] = {"model": ev["conditions"][RATE_HZ][name], "constant": ev["constant_conditions"][RATE_HZ]}
    return out


def _figure(rows: list[dict], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    its = [r["iteration"] for r in rows]
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.6))
    for ax, key, label in zip(axes, ("val_loss", "abs_rel", "si_log", "scale"),
                              ("loss", "abs rel (index 0)", "SI log (index 0)", "scale: median(prediction) / median(truth)")):
        if key == "val_loss":
            ax.plot(its, [r["train_loss"] for r in rows], label="training (mean since last)")
            ax.plot(its, [r["val_loss"] for r in rows], label="validation")
        else:
            ax.plot(its, [r["val"]["model"].get(key) for r in rows], marker="o", label="model")
            ax.axhline(rows[-1]["val"]["constant"].get(key) or float("nan"), color="gray", ls="--", label="constant")
        ax.set_title(label)
        ax.set_xlabel("iteration")
        ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)


def _per_recording(row: dict) -> dict[str, tuple[float, int]]:
    """{preset: (abs rel, frames)} of a checkpoint's validation scores: one recording per preset in a designed split."""
    return {k: (v["abs_rel"], v["frames"]) for k, v in row["val"]["conditions"]["model"]["weather"].items()}


def _pooled(row: dict, keep: list[str]) -> float:
    cells = _per_recording(row)
    return sum(cells[k][0] * cells[k][1] for k in keep) / sum(cells[k][1] for k in keep)


def summary(paths: list[Path]) -> str:
    """The markdown table of ``--summary`` (module docstring)."""
    lines = ["| run | settings | abs rel at each checkpoint (scale) | constant | chosen on loss, left-out recording | "
             "chosen on abs rel, left-out recording |", "|---|---|---|--:|--:|--:|"]
    for path in paths:
        rows = [json.loads(line) for line in path.read_text().splitlines()]
        presets = list(_per_recording(rows[0]))
        on_loss, on_abs_rel = [], []
        for held in presets:
            others = [p for p in presets if p != held]
            on_loss.append(_pooled(min(rows, key=lambda r: r["val_loss"]), [held]))
            on_abs_rel.append(_pooled(min(rows, key=lambda r: _pooled(r, others)), [held]))
        curve = ", ".join(f"{r['val']['model']['abs_rel']:.2f} ({r['val']['model']['scale']:.2f})" for r in rows)
        lines.append(f"| {path.stem} | {rows[0]['settings'] or 'the profile'} | {curve} | {rows[0]['val']['constant']['abs_rel']:.3f} | "
                     f"{sum(on_loss) / len(on_loss):.3f} | {sum(on_abs_rel) / len(on_abs_rel):.3f} |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--summary", type=Path, nargs="+", help="print the table of these runs' files, and train nothing")
    p.add_argument("--data", type=Path, help="a dataset with train and val splits (the profile's)")
    p.add_argument("--profile", default="quick")
    p.add_argument("--model", default="i")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--iterations", type=int, default=1200)
    p.add_argument("--every", type=int, default=100)
    p.add_argument("--set", type=_setting, action="append", default=[], metavar="NAME=VALUE", help="a profile setting")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", type=Path, help="JSON lines; the run's folder is --out without its suffix")
    a = p.parse_args()
    if a.summary:
        print(summary(a.summary))
        return
    if a.data is None or a.out is None:
        p.error("--data and --out are needed to train (or --summary FILES)")
    torch.set_num_threads(a.threads)
    profile = get_profile(a.profile).with_overrides(iterations=a.iterations, checkpoint_every=a.every, val_every=a.every,
                                                    threads=a.threads, **dict(a.set))
    run_dir = a.out.with_suffix("")
    val_keys = sequence_keys(a.data, "val")
    max_depth_m = float(load_manifest(a.data)["configs"]["render"]["max_depth_m"])
    constant_m = float(torch.tensor(mean_log_depth(a.data, sequence_keys(a.data, "train"), max_depth_m)).exp())
    a.out.parent.mkdir(parents=True, exist_ok=True)
    rows = []
    history = model_dir(run_dir, a.model, a.seed) / "history.jsonl"
    fit_ds, fit_indices = offset_samples(profile, a.data, build(a.model, profile, a.seed).event_input, a.seed)
    for stop in range(a.every, a.iterations + 1, a.every):
        t0 = time.perf_counter()
        train_model(a.model, profile, a.data, run_dir, seed=a.seed, device="cpu", stop_after=stop, progress=False)
        train_s = time.perf_counter() - t0
        lines = [json.loads(line) for line in history.read_text().splitlines()]
        recent = [r for r in lines if stop - a.every < r["iteration"] <= stop]
        model = _load(run_dir, a.model, a.seed, profile)
        if fit_ds is not None:  # the net as its validation saw it (benchmark.train.calibrated)
            model = calibrated(model, fit_ds, fit_indices, profile, torch.device("cpu"))[0].eval()
        t0 = time.perf_counter()
        row = {"iteration": stop, "train_loss": sum(r["loss"] for r in recent) / len(recent),
               "val_loss": recent[-1].get("val_loss"), "train_s": train_s,
               "val": _validation_scores(model, a.model, a.data, val_keys, profile, constant_m, max_depth_m),
               "settings": dict(a.set)}
        row["eval_s"] = time.perf_counter() - t0
        rows.append(row)
        with open(a.out, "a") as fh:
            fh.write(json.dumps(row) + "\n")
        print(f"{a.model} it {stop}: val loss {row['val_loss']:.4f} abs rel {row['val']['model']['abs_rel']:.3f} "
              f"(constant {row['val']['constant']['abs_rel']:.3f}) SI log {row['val']['model']['si_log']:.1f} "
              f"scale {row['val']['model']['scale']:.2f}  [{train_s:.0f} + {row['eval_s']:.0f} s]", flush=True)
    _figure(rows, a.out.with_suffix(".png"), f"{a.model} seed {a.seed}, {a.profile} profile, {dict(a.set) or 'as the profile'}")


def _load(run_dir: Path, name: str, seed: int, profile) -> torch.nn.Module:
    """The net of ``last.pt`` (the weights at the stop), in eval mode."""
    model = build(name, profile, seed)
    model.load_state_dict(load_state(model_dir(run_dir, name, seed) / LAST_NAME)["model"])
    return model.eval()


if __name__ == "__main__":
    main()
