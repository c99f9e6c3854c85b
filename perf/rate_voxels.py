"""What a lower render rate changes in the events: two renders of the same drives compared.

The same sequences (same town, index and seed) rendered with ``--events`` at two ``--rate`` values
drive the same way (the physics runs at 1 kHz whatever the render rate), so their events differ
only through the frames the converter interpolates between. Per sequence this prints the event
counts and, for signed event-count grids over ``--bin-ms`` bins (8 ms: the quick profile's voxel
bin, 40 ms over 5 bins) and over 40 ms, the Pearson correlation and the L1 difference relative to
the first render's grids::

    eventsim render --town 1 --sequences 2 --seconds 4 --resolution 160x80 --workers 2 --events --out A
    eventsim render --town 1 --sequences 2 --seconds 4 --resolution 160x80 --workers 2 --events --rate 250 --out B
    .venv/bin/python perf/rate_voxels.py A B
"""

import argparse
from pathlib import Path

import numpy as np

from eventsim.formats.events_h5 import EVENTS_NAME, EventsReader


def count_grids(events: dict[str, np.ndarray], width: int, height: int, bin_us: int, t_end_us: int) -> np.ndarray:
    """Signed event counts (+1 per ON, -1 per OFF) per ``bin_us`` bin and pixel, bins covering [0, t_end_us)."""
    bins = int(t_end_us // bin_us)
    b = events["t"] // bin_us
    keep = b < bins
    grids = np.zeros((bins, height, width), np.int32)
    np.add.at(grids, (b[keep], events["y"][keep].astype(np.int64), events["x"][keep].astype(np.int64)),
              np.where(events["p"][keep] > 0, 1, -1))
    return grids


def compare(a: Path, b: Path, bins_ms: tuple[float, ...]) -> dict[str, float]:
    with EventsReader(a) as ra, EventsReader(b) as rb:
        ea, eb = ra.slice(), rb.slice()
        width, height = ra.width, ra.height
    t_end = int(min(ea["t"][-1], eb["t"][-1]))
    row: dict[str, float] = {"events_a": len(ea["t"]), "events_b": len(eb["t"])}
    for ms in bins_ms:
        ga, gb = (count_grids(e, width, height, int(ms * 1000), t_end) for e in (ea, eb))
        row[f"corr_{ms:g}ms"] = float(np.corrcoef(ga.ravel(), gb.ravel())[0, 1])
        row[f"l1_{ms:g}ms"] = float(np.abs(ga - gb).sum() / max(np.abs(ga).sum(), 1))
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("a", type=Path, help="dataset folder of the first render (the reference)")
    parser.add_argument("b", type=Path, help="dataset folder of the same sequences rendered otherwise")
    parser.add_argument("--bin-ms", type=float, nargs="+", default=[8.0, 40.0])
    args = parser.parse_args()
    files = sorted(args.a.glob(f"town*/seq_*/{EVENTS_NAME}"))
    if not files:
        raise SystemExit(f"{args.a}: no town*/seq_*/{EVENTS_NAME}; render with --events first")
    for fa in files:
        fb = args.b / fa.relative_to(args.a)
        if not fb.exists():
            raise SystemExit(f"{fb}: missing; render the same towns and sequences into {args.b}")
        row = compare(fa, fb, tuple(args.bin_ms))
        figures = "  ".join(f"{k} {v:.4f}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items())
        print(f"{fa.parent.relative_to(args.a)}  events {row['events_b'] / row['events_a'] - 1:+.1%}  {figures}")


if __name__ == "__main__":
    main()
