"""``benchmark run``: data (generate or reuse) -> train every model -> evaluate -> report.

A thin shell over :mod:`benchmark.data`, :mod:`benchmark.train`, :mod:`benchmark.evaluate` and
:mod:`benchmark.report`. Every stage leaves files, so an interrupted run resumes: finished sequences
and trained models are reused, a model's training continues from its last checkpoint.
"""

import logging
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any, Optional

import click

from benchmark.profiles import MODEL_NAMES, PROFILES, get_profile

__all__ = ["main", "run_benchmark"]

log = logging.getLogger("benchmark")


class BenchmarkError(click.ClickException):
    pass


def _machine() -> dict[str, Any]:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import torch

    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    return {"cpu": cpu, "cpus": os.cpu_count(), "gpu": gpu, "platform": platform.platform(), "python": platform.python_version(),
            "load_start": [round(x, 2) for x in os.getloadavg()]}


def _versions() -> dict[str, str]:
    import numpy
    import torch

    import eventsim

    out = {"eventsim": eventsim.__version__, "torch": torch.__version__, "numpy": numpy.__version__}
    for mod in ("mujoco", "zarr", "h5py"):
        try:
            out[mod] = __import__(mod).__version__
        except ImportError:
            pass
    return out


def _import_ray():
    try:
        import ray
    except ImportError:
        raise BenchmarkError("--ray-address needs Ray, which is not installed: pip install 'eventsim[ray]'") from None
    return ray


def _train_all(models: list[str], profile, data_root: Path, run_dir: Path, seed: int, device: str, ray_address: Optional[str]) -> dict[str, Any]:
    from benchmark.train import train_model, train_task

    if ray_address is None:
        return {name: train_model(name, profile, data_root, run_dir, seed=seed, device=device) for name in models}
    ray = _import_ray()
    started_here = not ray.is_initialized()
    if started_here:  # "local": a private single-machine cluster, as eventsim's --ray-address
        ray.init(**({"include_dashboard": False} if ray_address == "local" else {"address": ray_address}))
    try:
        remote = ray.remote(num_gpus=1)(train_task)
        refs = {name: remote.remote(name, profile.name, str(data_root.resolve()), str(run_dir.resolve()), seed, profile.threads) for name in models}
        log.info("training %d models as Ray tasks (one GPU each) on %s", len(refs), ray_address)
        return {name: ray.get(ref) for name, ref in refs.items()}
    finally:
        if started_here:
            ray.shutdown()


def run_benchmark(*, profile_name: str, data: Optional[Path], run_dir: Path, models: list[str], seed: int = 0,
                  device: Optional[str] = None, threads: Optional[int] = None, ray_address: Optional[str] = None) -> dict[str, Any]:
    """The whole benchmark; returns the results dict also written to ``run_dir/results.json``."""
    import torch

    from benchmark import data as data_mod
    from benchmark.evaluate import evaluate, mean_log_depth, qualitative_picks
    from benchmark.report import write_report
    from eventsim.formats.manifest import MANIFEST_NAME
    from eventsim.render.config import RenderConfig
    from ramnet.checkpoint import load_checkpoint

    profile = get_profile(profile_name)
    if ray_address is not None:
        _import_ray()  # fail before the data stage, not after it
    threads = threads or profile.threads
    torch.set_num_threads(threads)
    device = device or ("cuda" if torch.cuda.is_available() else "cpu")
    machine = _machine()
    t_start = time.perf_counter()
    run_dir.mkdir(parents=True, exist_ok=True)

    # --- data
    t0 = time.perf_counter()
    if data is None:
        data = Path("benchmark-data") / profile.name
        summary = data_mod.ensure_dataset(data, profile.data)
    elif (data / MANIFEST_NAME).exists() and not _is_profile_dataset(data, profile):
        summary = data_mod.check_dataset(data)  # the user's own dataset: used as it is
        summary["stages"] = {"render_s": 0.0, "convert_s": 0.0, "reused": True}
    else:
        summary = data_mod.ensure_dataset(data, profile.data)
    data_s = time.perf_counter() - t0
    render_config = summary.get("render_config") or {}
    max_depth_m = float(render_config.get("max_depth_m", RenderConfig.max_depth_m))
    label_rate_hz = int(render_config.get("label_rate_hz", RenderConfig.label_rate_hz))
    log.info("data %s ready (%.0f s): %s", data, data_s, {k: len(v) for k, v in summary["splits"].items()})

    # --- training
    t0 = time.perf_counter()
    training = _train_all(models, profile, data, run_dir, seed, device, ray_address)
    train_s = time.perf_counter() - t0

    # --- evaluation
    t0 = time.perf_counter()
    from benchmark.train import model_dir

    trained = {}
    for name in models:
        model, encoding, extra = load_checkpoint(model_dir(run_dir, name) / "best.pt")
        trained[name] = model
    test_keys = summary["splits"]["test"]
    constant_m = float(torch.tensor(mean_log_depth(data, summary["splits"]["train"], max_depth_m)).exp())
    picks = qualitative_picks(data, test_keys, int(round(label_rate_hz / profile.eval_frame_rates_hz[0])), profile.warmup_grids,
                              profile.qualitative_frames)
    evaluation = evaluate(trained, data, test_keys, frame_rates_hz=profile.eval_frame_rates_hz, warmup_grids=profile.warmup_grids,
                          constant_depth_m=constant_m, max_depth_m=max_depth_m, depth_encoding=encoding, device=device, picks=tuple(picks))
    eval_s = time.perf_counter() - t0

    machine["load_end"] = [round(x, 2) for x in os.getloadavg()]
    results = {
        "format": "benchmark-results/1",
        "config": {"profile": profile.to_dict(), "models": models, "seed": seed, "device": device, "threads": threads,
                   "max_depth_m": max_depth_m, "constant_depth_m": constant_m, "depth_encoding": encoding.to_dict(),
                   "ray_address": ray_address, "command": " ".join(sys.argv)},
        "data": summary,
        "versions": _versions(),
        "machine": machine,
        "stages": {"data_s": data_s, "train_s": train_s, "eval_s": eval_s},
        "wall_seconds": time.perf_counter() - t_start,
        "training": training,
        "evaluation": evaluation,
    }
    paths = write_report(run_dir, results)
    log.info("report: %s", ", ".join(str(p) for p in paths.values()))
    return results


def _is_profile_dataset(data: Path, profile) -> bool:
    """Whether ``data`` was generated for this profile (then missing pieces are generated too)."""
    from benchmark.data import expected_render_config
    from eventsim.formats.manifest import load_manifest

    return load_manifest(data).get("configs", {}).get("render") == expected_render_config(profile.data)


def _parse_models(_ctx, _param, value: tuple[str, ...]) -> list[str]:
    names = [n.strip() for v in value for n in v.split(",") if n.strip()] or list(MODEL_NAMES)
    unknown = [n for n in names if n not in MODEL_NAMES]
    if unknown:
        raise click.BadParameter(f"unknown model(s) {unknown}; choose from {', '.join(MODEL_NAMES)}")
    return list(dict.fromkeys(names))


@click.group()
@click.option("-v", "--verbose", is_flag=True, help="Log debug messages.")
def main(verbose: bool) -> None:
    """Train and score RAM Net and the paper's baselines on data generated by eventsim."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    for name in ("benchmark", "eventsim"):
        logging.getLogger(name).setLevel(logging.DEBUG if verbose else logging.INFO)


@main.command()
@click.option("--data", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Dataset folder. Default: benchmark-data/<profile>, generated on the first run (render + convert) and reused later. "
                   "A folder made for the profile is completed if parts are missing; any other dataset is used as it is.")
@click.option("--profile", "profile_name", type=click.Choice(sorted(PROFILES)), default="quick", show_default=True,
              help="quick: 60 min on a 2-core CPU; paper: the paper's settings (GPU); smoke: minutes, for tests.")
@click.option("--models", multiple=True, callback=_parse_models, help=f"Models to train, comma-separated or repeated [default: all: {','.join(MODEL_NAMES)}].")
@click.option("--out", "run_dir", type=click.Path(file_okay=False, path_type=Path), default=None, help="Run folder [default: runs/<profile>]. Rerunning resumes it.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Seed of the weights and of the sample order.")
@click.option("--device", type=click.Choice(["cpu", "cuda"]), default=None, help="Torch device [default: cuda if available].")
@click.option("--threads", type=click.IntRange(min=1), default=None, help="Torch intra-op threads [default: the profile's, 2 on the quick profile; 1 if another job shares a 2-core machine].")
@click.option("--ray-address", default=None, help="Train the models side by side as Ray tasks, one GPU each ('auto' or HOST:PORT).")
def run(data, profile_name, models, run_dir, seed, device, threads, ray_address) -> None:
    """Generate or reuse the data, train every model, evaluate on the test area, write the report."""
    from benchmark.data import DatasetError
    from eventsim.errors import USER_ERRORS

    run_dir = run_dir or Path("runs") / profile_name
    try:
        results = run_benchmark(profile_name=profile_name, data=data, run_dir=run_dir, models=models, seed=seed,
                                device=device, threads=threads, ray_address=ray_address)
    except (DatasetError, *USER_ERRORS) as exc:  # the stages' own errors name the file and the fix
        raise BenchmarkError(str(exc)) from None
    click.echo(f"results: {run_dir / 'results.md'} ({results['wall_seconds'] / 60:.1f} min)")


if __name__ == "__main__":
    main()
