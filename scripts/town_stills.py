"""A still of each town for the docs: rgb, depth and semantic labels side by side.

Usage:
    .venv/bin/python scripts/town_stills.py [--out docs/towns] [--seconds 3] [--towns 1 2 3 5]

Renders the first sequence of each of a town's splits (town 5: val and test, its two areas) with
the default camera for a few seconds of driving and writes the last label frame as PNG.
"""

import argparse
from pathlib import Path

import cv2

from eventsim.gl import configure_gl

configure_gl()

import eventsim  # noqa: E402
import scenes  # noqa: E402
from eventsim.render.config import RenderConfig  # noqa: E402
from eventsim.render.sequence import render_sequence  # noqa: E402
from eventsim.viz import colorize_depth, colorize_semantic, side_by_side  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("docs/towns"))
    ap.add_argument("--data", type=Path, default=Path("/tmp/eventsim-stills"))
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--towns", type=int, nargs="+", default=list(scenes.TOWNS))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    cfg = RenderConfig(seconds=args.seconds)
    for town in args.towns:
        splits = scenes.SPLITS[town]
        for index in range(len(splits)):  # sequences cycle through the splits: one of each
            store = render_sequence(root=str(args.data), town=town, index=index, master_seed=0, config=cfg.to_dict())
            g = eventsim.open_render(store)
            k = g["rgb"].shape[0] - 1
            still = side_by_side(g["rgb"][k], colorize_depth(g["depth"][k]), colorize_semantic(g["semantic"][k]),
                                 labels=(f"town {town} {g.attrs['split']} rgb", "depth (log)", "semantic (CARLA)"))
            name = f"town{town:02d}" + (f"_{g.attrs['split']}" if len(splits) > 1 else "") + ".png"
            cv2.imwrite(str(args.out / name), still[..., ::-1])
            print(args.out / name)


if __name__ == "__main__":
    main()
