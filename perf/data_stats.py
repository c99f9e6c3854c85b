"""Issue 12's realism figures of datasets against its targets (docs/REALISM.md, "Targets").

Usage:
    .venv/bin/python perf/data_stats.py DATA [DATA ...]            # one table row per town and dataset
    .venv/bin/python perf/data_stats.py DATA --json out.json       # also the full `eventsim info --stats --json` figures

Per group (each town, then all), from :func:`eventsim.tools.stats.dataset_stats`:
  road/building   events per pixel per second of road over building's, pooled over the group's
                  sequences (summed events over summed pixel-seconds); in brackets the mean over
                  sequences of the road's rate over the mean of the building's, which weighs every
                  sequence alike (issue 12's figures match this way of counting);
  sky             the sky's events per pixel per second, pooled (mean over sequences in brackets);
  steady sky      the same over the pixel-windows that are sky at both ends of their window, so
                  without the events of edges sweeping across the sky (eventsim.tools.stats);
  far, clear      share of the non-sky pixels between 250 m and max depth, over the group's
                  clear-weather sequences ("-" if it has none).
The targets (at 512x256; the road's is 0.4 at the quick profile's 160x80) are printed above the table.
"""

import argparse
import json
from pathlib import Path
from typing import Any

from eventsim.tools.dataset import find_sequences
from eventsim.tools.stats import dataset_stats

# --- targets of issue 12
ROAD_TO_BUILDING = {"512x256": 0.6, "160x80": 0.4}
SKY_MAX = 0.1
FAR_CLEAR_MIN = 0.01


def _rate(summary: dict[str, Any], cls: str) -> float | None:
    return summary["classes"].get(cls, {}).get("events_per_pixel_s")


def _mean(values: list[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return sum(kept) / len(kept) if kept else None


def _fmt(v: float | None, spec: str = ".3g") -> str:
    return "-" if v is None else format(v, spec)


def _rows(data: Path, stats: dict[str, Any]) -> list[str]:
    rows = []
    for name, g in stats["groups"].items():
        keys = [k for k in stats["sequences"] if name == "all" or k.startswith(name + "/")]
        per_seq = [stats["sequences"][k] for k in keys]
        road, building = _mean([_rate(s, "road") for s in per_seq]), _mean([_rate(s, "building") for s in per_seq])
        mean_ratio = road / building if road is not None and building else None
        far = g["far_share_non_sky_clear"]
        rows.append(f"| {data} | {name} | {g['sequences']} | {_fmt(_rate(g, 'road'))} | {_fmt(_rate(g, 'building'))} | "
                    f"{_fmt(g['road_to_building'], '.2f')} ({_fmt(mean_ratio, '.2f')}) | "
                    f"{_fmt(_rate(g, 'sky'))} ({_fmt(_mean([_rate(s, 'sky') for s in per_seq]))}) | "
                    f"{_fmt(g['steady_sky_events_per_pixel_s'])} | "
                    f"{_fmt(None if far is None else 100 * far, '.2f')}{'' if far is None else '%'} |")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", nargs="+", type=Path, help="dataset folders")
    parser.add_argument("--json", type=Path, default=None, help="write every dataset's full figures here")
    args = parser.parse_args()

    # --- measure
    everything = {str(d): dataset_stats(find_sequences(d)) for d in args.data}

    # --- report
    targets = ", ".join(f"{k} >= {v}" for k, v in ROAD_TO_BUILDING.items())
    print(f"targets: road/building {targets}; sky < {SKY_MAX} events per pixel per second; far, clear >= {100 * FAR_CLEAR_MIN:g}%")
    print("\n| dataset | group | sequences | road ev/px/s | building ev/px/s | road/building (mean over sequences) | "
          "sky ev/px/s (mean) | steady sky ev/px/s | non-sky 250 m-max, clear presets |")
    print("|---|---|--:|--:|--:|--:|--:|--:|--:|")
    for data, stats in everything.items():
        print("\n".join(_rows(Path(data), stats)))
    if args.json:
        args.json.write_text(json.dumps(everything, indent=1))


if __name__ == "__main__":
    main()
