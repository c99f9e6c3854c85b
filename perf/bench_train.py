"""Seconds per training iteration of each model, split into waiting for the batch and compute, per thread count.

One iteration is what ``benchmark run`` does per step (benchmark/train.py): get the batch (built from
render.zarr + events.h5: voxel grids, crop, flip; by the loop itself, or ahead by ``--loader-workers``
processes), forward, full backpropagation through the sample, Adam step. The data is a real
generated dataset, by default the quick profile's::

    .venv/bin/python perf/bench_train.py --data benchmark-data/quick             # threads 1 and 2, every model
    .venv/bin/python perf/bench_train.py --data DATA --models e --threads 2 --iterations 10 --json out.json
    .venv/bin/python perf/bench_train.py --profile paper --data DATA --device cuda --precision bf16 --channels-last
    .venv/bin/python perf/bench_train.py --data DATA --threads 1 --side-by-side 2 --competitor   # a busy machine

Each thread count runs in a fresh process (torch fixes its thread pool on first use). The first
iteration is untimed (allocator and kernel warm-up); the median of the others is reported.
``--side-by-side N`` runs N such processes at once (as ``benchmark run --train-workers N`` trains), and
reports each one's seconds per iteration and their sum as work per second (``it/s``).
``--competitor`` keeps one CPU-bound process (``while True: pass``, in its own session, so in its own
scheduling group as a user's other program is) running at normal priority throughout.
"""

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

from benchmark.profiles import PRECISIONS, get_profile
from eventsim.formats.manifest import MANIFEST_NAME
from ramnet.registry import list_models


def time_model(name: str, data: Path, profile, iterations: int, device_name: str) -> dict[str, float]:
    import torch

    from benchmark import train as T
    from ramnet.execution import place_model, resolve_device

    device = resolve_device(device_name)
    model = place_model(T.build(name, profile, seed=0), device, channels_last=profile.channels_last)
    optimizer = torch.optim.Adam(model.parameters(), lr=profile.lr)
    ds = T.training_samples(profile, data, model.event_input, seed=0)
    batches = iter(T.training_loader(ds, range(iterations + 1), profile.batch_size, 0, profile.loader_workers, device))
    load, compute = [], []
    for it in range(iterations + 1):
        t0 = time.perf_counter()
        batch = {k: v.to(device) for k, v in next(batches).items()}
        t1 = time.perf_counter()
        T.train_step(model, optimizer, batch, profile)
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        t2 = time.perf_counter()
        if it:
            load.append(t1 - t0)
            compute.append(t2 - t1)
    return {"load_s": statistics.median(load), "compute_s": statistics.median(compute),
            "total_s": statistics.median(a + b for a, b in zip(load, compute))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, default=Path("benchmark-data/quick"), help="a generated dataset folder")
    parser.add_argument("--profile", default="quick", help="the profile whose crop, batch and widths are used")
    parser.add_argument("--models", nargs="+", default=list_models(), choices=list_models())
    parser.add_argument("--threads", nargs="+", type=int, default=[1, 2])
    parser.add_argument("--iterations", type=int, default=5, help="timed iterations per model")
    parser.add_argument("--device", default="auto", help="cpu, cuda, or auto (cuda if available)")
    parser.add_argument("--precision", choices=PRECISIONS, default=None, help="default: the profile's")
    parser.add_argument("--channels-last", action="store_true", help="NHWC weights and activations")
    parser.add_argument("--loader-workers", type=int, default=None, help="batch-building processes (default: the profile's)")
    parser.add_argument("--side-by-side", type=int, default=1, help="processes timed at once, each with --threads threads")
    parser.add_argument("--competitor", action="store_true", help="one CPU-bound process runs beside the timed ones")
    parser.add_argument("--json", default=None, help="also write the results to this file")
    parser.add_argument("--child", nargs=2, metavar=("MODEL", "THREADS"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    given = {"precision": args.precision, "loader_workers": args.loader_workers, "channels_last": args.channels_last or None}
    profile = get_profile(args.profile).with_overrides(**{k: v for k, v in given.items() if v is not None})
    if args.child:
        import torch

        torch.set_num_threads(int(args.child[1]))
        print(json.dumps(time_model(args.child[0], args.data, profile, args.iterations, args.device)))
        return
    if not (args.data / MANIFEST_NAME).exists():
        sys.exit(f"{args.data}: no {MANIFEST_NAME}; generate one first (benchmark run --profile {args.profile}, or eventsim render + convert)")
    competitor = subprocess.Popen([sys.executable, "-c", "while True: pass"], start_new_session=True) if args.competitor else None
    rows = []
    try:
        for threads in args.threads:
            for name in args.models:
                cmd = [sys.executable, __file__, "--data", str(args.data), "--profile", args.profile, "--iterations", str(args.iterations),
                       "--device", args.device, "--precision", profile.precision, "--loader-workers", str(profile.loader_workers),
                       *(["--channels-last"] if profile.channels_last else []), "--child", name, str(threads)]
                children = [subprocess.Popen(cmd, stdout=subprocess.PIPE) for _ in range(args.side_by_side)]
                timed = [json.loads(child.communicate()[0].decode().splitlines()[-1]) for child in children]
                row = {"model": name, "threads": threads, "device": args.device, "precision": profile.precision,
                       "channels_last": profile.channels_last, "loader_workers": profile.loader_workers,
                       "side_by_side": args.side_by_side, "competitor": args.competitor,
                       **{k: statistics.mean(t[k] for t in timed) for k in timed[0]},
                       "per_process_total_s": [t["total_s"] for t in timed],
                       "iterations_per_s": sum(1 / t["total_s"] for t in timed)}
                rows.append(row)
                print(f"threads={threads} x{args.side_by_side}{' +competitor' if args.competitor else ''} {name:7s} load {row['load_s']:.3f} s  "
                      f"compute {row['compute_s']:.3f} s  total {row['total_s']:.3f} s/it  ({row['iterations_per_s']:.3f} it/s)", flush=True)
    finally:
        if competitor is not None:
            competitor.kill()
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
