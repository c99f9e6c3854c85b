"""Render-stage throughput on the real towns.

Usage:
    .venv/bin/python perf/bench_render.py [--towns 1 2 3 5] [--frames 300] [--seconds 2] [--size 512x256] [--supersample 2] [--shadows]
        [--view-distance 250] [--no-end-to-end] [--json OUT]
    .venv/bin/python perf/bench_render.py --against OLD_RENDERER_PY [--towns ...] [--frames 300]
    .venv/bin/python perf/bench_render.py --breakdown [--towns ...] [--frames 300]

For each town it measures, in one process and in two processes side by side (one per core):
  - the 500 Hz path: gray frames/s (lit pass + RGB read-back + gray conversion + culling),
  - label frames/s (lit pass with depth + segmentation pass + class mapping),
  - physics steps/s of the ego car and traffic,
and end to end (``render_sequence``: physics at 1 kHz, 500 Hz gray, 25 Hz labels, compression,
writing) the wall seconds per simulated second, with 1 worker and with 2 workers on 2 sequences.
Figures go to docs/PERFORMANCE.md. Timings on the CI VM vary by about +-15 %: run it twice.

``--against`` compares this renderer with another version of eventsim/render/renderer.py (for
example the committed one: ``git show HEAD:eventsim/render/renderer.py > /tmp/before.py``): both
render every frame of the same drive in one process, in alternating order (A B, B A, ...), so that
the machine's load weighs on both alike; it reports each one's gray frames/s and how their images
differ (gray frames; rgb, depth and classes at every fifth frame).

``--breakdown`` splits a gray frame of this renderer into its steps (each timed alone, glFinish
after each GL step): culling, ``mjv_updateScene``, the ground's placement and the draw-order sort, the lit pass, the read-back,
the block mean and gray conversion, and two reference passes: an empty scene (clear, sky, haze)
and the ground plane alone (drawn coarse, as the renderer draws it).
"""

import argparse
import importlib.util
import json
import multiprocessing as mp
import platform
import statistics
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from unittest import mock

# --- set-up: GL before mujoco ------------------------------------------------------------
from eventsim.gl import configure_gl

configure_gl()

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import scenes  # noqa: E402
from eventsim.render import sequence  # noqa: E402
from eventsim.render.config import RenderConfig  # noqa: E402
from eventsim.render.renderer import box_mean, gray_of_rgb  # noqa: E402
from eventsim.render.sequence import camera_renderer, render_sequence  # noqa: E402
from eventsim.seeds import sequence_seed  # noqa: E402


def _drive(town: int, cfg: RenderConfig):
    """Scene, model, data and driver of sequence 0 of master seed 0 in ``town``, reset."""
    seed = sequence_seed(0, town, 0)
    split = scenes.town_split(town, 0)
    scene = scenes.build_scene(town, seed=seed, camera=scenes.CameraConfig(width=cfg.width, height=cfg.height), split=split)
    model = scene.compile()
    data = mujoco.MjData(model)
    driver = scene.make_driver(model, data, np.random.default_rng(seed))
    driver.reset()
    return scene, model, data, driver


def measure_town(town: int, frames: int, settings: dict) -> dict:
    """Per-pass throughput while driving through ``town`` (one process), RenderConfig(**settings)."""
    cfg = RenderConfig(**settings)
    scene, model, data, driver = _drive(town, cfg)
    out = {"town": town, "ngeom": int(model.ngeom), "settings": settings}
    with camera_renderer(model, cfg, scene.weather) as r:
        drawn, gray_s, label_s, phys_s = [], 0.0, 0.0, 0.0
        for i in range(frames):
            t0 = time.perf_counter()
            for _ in range(cfg.steps_per_frame):
                driver.step()
            t1 = time.perf_counter()
            r.gray(data)
            t2 = time.perf_counter()
            phys_s += t1 - t0
            gray_s += t2 - t1
            drawn.append(r.drawn_geoms)
            if i % 5 == 0:
                t3 = time.perf_counter()
                r.labels(data)
                label_s += time.perf_counter() - t3
        out.update(
            gray_fps=frames / gray_s,
            label_fps=(frames // 5 + (frames % 5 > 0)) / label_s,
            physics_steps_per_s=frames * cfg.steps_per_frame / phys_s,
            drawn_geoms_median=float(statistics.median(drawn)),
        )
    return out


def _renderer_class(path: str) -> type:
    """CameraRenderer of the renderer.py at ``path``, imported under its own module name."""
    spec = importlib.util.spec_from_file_location("_renderer_against", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.CameraRenderer


def _timed(renderer, call, data) -> tuple[float, float, object]:
    renderer._gl.make_current()  # two renderers, two GL contexts in one thread
    t0, c0 = time.perf_counter(), time.process_time()
    out = call(renderer, data)
    return time.perf_counter() - t0, time.process_time() - c0, out


def _differences(before: np.ndarray, after: np.ndarray) -> dict:
    """Largest and summed absolute difference (over pixels and channels), pixels that differ, pixels."""
    d = np.abs(before.astype(np.float64) - after.astype(np.float64)).reshape(before.shape[0], before.shape[1], -1)
    return {"max": float(d.max()), "sum": float(d.sum()), "pixels": int(np.count_nonzero(d.max(-1))), "n": d.shape[0] * d.shape[1]}


def _merge(total: dict | None, one: dict) -> dict:
    if total is None:
        return one
    return {k: max(total[k], one[k]) if k == "max" else total[k] + one[k] for k in one}


def compare_town(town: int, frames: int, settings: dict, against: str, after_path: str | None = None,
                 warmup: int = 3) -> dict:
    """Gray frames/s of the renderer at ``against`` (before) and this one or ``after_path`` (after),
    interleaved on one drive, and the differences of their images: per image kind, the largest and
    the mean absolute difference (mean over pixels and channels) and the fraction of pixels that differ."""
    cfg = RenderConfig(**settings)
    scene, model, data, driver = _drive(town, cfg)
    with mock.patch.object(sequence, "CameraRenderer", _renderer_class(against)):
        before = camera_renderer(model, cfg, scene.weather)
    after_class = _renderer_class(after_path) if after_path else sequence.CameraRenderer
    with mock.patch.object(sequence, "CameraRenderer", after_class):
        after = camera_renderer(model, cfg, scene.weather)
    gray = lambda r, d: r.gray(d)  # noqa: E731
    labels = lambda r, d: r.labels(d)  # noqa: E731
    wall, cpu = {"before": 0.0, "after": 0.0}, {"before": 0.0, "after": 0.0}
    diff: dict[str, dict | None] = {"gray": None, "rgb": None, "depth": None, "semantic": None}
    with before, after:
        renderers = {"before": before, "after": after}
        for i in range(warmup + frames):
            for _ in range(cfg.steps_per_frame):
                driver.step()
            order = ("before", "after") if i % 2 == 0 else ("after", "before")
            out = {}
            for name in order:
                w, c, out[name] = _timed(renderers[name], gray, data)
                if i >= warmup:
                    wall[name] += w
                    cpu[name] += c
            if i < warmup:
                continue
            diff["gray"] = _merge(diff["gray"], _differences(out["before"], out["after"]))
            if i % 5 == 0:
                lab = {name: _timed(renderers[name], labels, data)[2] for name in order}
                for k, key in enumerate(("rgb", "depth", "semantic")):
                    diff[key] = _merge(diff[key], _differences(lab["before"][k], lab["after"][k]))
    row = {"town": town, "ngeom": int(model.ngeom), "settings": settings, "frames": frames}
    for name in ("before", "after"):
        row[f"gray_fps_{name}"] = frames / wall[name]
        row[f"gray_fps_cpu_{name}"] = frames / cpu[name]
    row["ratio"] = row["gray_fps_after"] / row["gray_fps_before"]
    row["ratio_cpu"] = row["gray_fps_cpu_after"] / row["gray_fps_cpu_before"]
    for key, d in diff.items():
        row[f"{key}_max_diff"] = d["max"]
        row[f"{key}_mean_diff"] = d["sum"] / d["n"] / (3 if key == "rgb" else 1)
        row[f"{key}_pixels_differing"] = d["pixels"] / d["n"]
    return row


def breakdown_town(town: int, frames: int, settings: dict) -> dict:
    """Median milliseconds of each step of a gray frame while driving through ``town`` (module docstring)."""
    cfg = RenderConfig(**settings)
    scene, model, data, driver = _drive(town, cfg)
    steps: dict[str, list[float]] = {}

    def timed(name, fn, *args):
        t0 = time.perf_counter()
        out = fn(*args)
        steps.setdefault(name, []).append(1e3 * (time.perf_counter() - t0))
        return out

    def lit(r, ngeom=None):
        if ngeom is not None:
            r._scene.ngeom = ngeom
        r._render(r._rect_ss, shadows=r._shadows)
        mujoco.mjr_finish()

    def small(r):
        mujoco.mjr_render(mujoco.MjrRect(0, 0, 64, 32), r._scene, r._context)
        mujoco.mjr_finish()

    def rgba(r):
        r._context.readPixelFormat = 0x1908  # GL_RGBA
        mujoco.mjr_readPixels(rgba_buffer, None, r._rect_ss, r._context)
        r._context.readPixelFormat = 0x1907  # GL_RGB, MuJoCo's default

    rgba_buffer = np.empty((cfg.height * cfg.supersample, cfg.width * cfg.supersample, 4), np.uint8)
    with camera_renderer(model, cfg, scene.weather) as r:
        for _ in range(frames):
            for _ in range(cfg.steps_per_frame):
                driver.step()
            # internals of CameraRenderer, one step at a time; the ground plane is the model's geom 0
            timed("cull", r._cull, data)
            update = (model, data, r._option, None, r._camera, mujoco.mjtCatBit.mjCAT_ALL, r._scene)
            timed("updateScene", mujoco.mjv_updateScene, *update)
            n = r._scene.ngeom
            timed("pass: empty scene", lit, r, 0)
            timed("pass: ground plane alone", lit, r, 1)
            r._scene.ngeom = n
            timed("pass: model order", lit, r)
            timed("ground placed + sort", r._arrange, data)
            timed("pass: sorted, 64x32 (draws and vertices, little fill)", small, r)
            timed("pass: lit (sorted)", lit, r)
            timed("read-back RGBA", rgba, r)
            timed("read-back", mujoco.mjr_readPixels, r._rgb_ss, None, r._rect_ss, r._context)
            timed("block mean, flip, gray", lambda: gray_of_rgb(np.ascontiguousarray(box_mean(r._rgb_ss, r._ss)[::-1])))
            timed("gray() whole", r.gray, data)
    return {"town": town, "ngeom": int(model.ngeom), "settings": settings,
            **{f"ms {k}": float(statistics.median(v)) for k, v in steps.items()}}


def _pair(fn, *args) -> list:
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(2, mp_context=ctx) as pool:
        return [f.result() for f in [pool.submit(fn, *args), pool.submit(fn, *args)]]


def _end_to_end(town: int, index: int, seconds: float, root: str, settings: dict) -> float:
    cfg = RenderConfig(seconds=seconds, **settings)
    t0 = time.perf_counter()
    render_sequence(root=root, town=town, index=index, master_seed=0, config=cfg.to_dict())
    return time.perf_counter() - t0


def _print_comparison(rows: list[dict]) -> None:
    print("\n| town | gray fps before | after | ratio (CPU time) | gray: max / mean diff, % px | rgb: max / mean | "
          "depth: max, % px | classes: % px |", file=sys.stderr)
    print("|---|--:|--:|--:|---|---|---|---|", file=sys.stderr)
    for r in rows:
        print(f"| {r['town']} | {r['gray_fps_before']:.1f} | {r['gray_fps_after']:.1f} | {r['ratio']:.2f} ({r['ratio_cpu']:.2f}) | "
              f"{r['gray_max_diff']:.0f} / {r['gray_mean_diff']:.4f}, {100 * r['gray_pixels_differing']:.3f} | "
              f"{r['rgb_max_diff']:.0f} / {r['rgb_mean_diff']:.4f} | {r['depth_max_diff']:.3g}, {100 * r['depth_pixels_differing']:.3f} | "
              f"{100 * r['semantic_pixels_differing']:.3f} |", file=sys.stderr)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--towns", type=int, nargs="+", default=list(scenes.TOWNS))
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--size", type=str, default=f"{RenderConfig.width}x{RenderConfig.height}", help="WIDTHxHEIGHT")
    ap.add_argument("--supersample", type=int, default=RenderConfig.supersample)
    ap.add_argument("--shadows", action="store_true")
    ap.add_argument("--view-distance", type=float, default=RenderConfig.view_distance_m, help="0: no distance rule")
    ap.add_argument("--no-end-to-end", action="store_true", help="per-pass figures only")
    ap.add_argument("--json", type=str, default=None)
    ap.add_argument("--against", type=str, default=None,
                    help="another renderer.py: interleaved before/after gray frames/s and image differences")
    ap.add_argument("--after", type=str, default=None, help="with --against: the renderer.py to compare (default: this one)")
    ap.add_argument("--breakdown", action="store_true", help="milliseconds per step of a gray frame")
    args = ap.parse_args()
    width, height = (int(v) for v in args.size.lower().split("x"))
    settings = {"width": width, "height": height, "supersample": args.supersample, "shadows": args.shadows, "view_distance_m": args.view_distance or None}
    if args.against or args.breakdown:
        rows = []
        for town in args.towns:
            if args.against:
                rows.append(compare_town(town, args.frames, settings, args.against, args.after))
            else:
                rows.append(breakdown_town(town, args.frames, settings))
            print(json.dumps(rows[-1]), flush=True)
        if args.against:
            _print_comparison(rows)
        if args.json:
            with open(args.json, "w") as fh:
                json.dump({"machine": platform.uname()._asdict(), "results": rows}, fh, indent=1)
        return
    results = []
    for town in args.towns:
        one = measure_town(town, args.frames, settings)
        two = _pair(measure_town, town, args.frames, settings)
        e2e_1 = e2e_2 = float("nan")
        with tempfile.TemporaryDirectory() as root:
            if not args.no_end_to_end:
                e2e_1 = _end_to_end(town, 0, args.seconds, root, settings)
                ctx = mp.get_context("spawn")
                with ProcessPoolExecutor(2, mp_context=ctx) as pool:
                    t0 = time.perf_counter()
                    list(pool.map(_end_to_end, [town, town], [2, 4], [args.seconds] * 2, [root] * 2, [settings] * 2))
                    e2e_2 = time.perf_counter() - t0
        row = {
            **one,
            "gray_fps_2proc_total": sum(p["gray_fps"] for p in two),
            "label_fps_2proc_total": sum(p["label_fps"] for p in two),
            "wall_s_per_sim_s_1worker": e2e_1 / args.seconds,
            "wall_s_per_sim_s_2workers": e2e_2 / (2 * args.seconds),
        }
        results.append(row)
        print(json.dumps(row), flush=True)
    print(f"\n| town | geoms | drawn (median) | gray fps 1 proc | gray fps 2 procs | label fps 1 proc | label fps 2 procs | physics steps/s | wall s / sim s, 1 worker | 2 workers |", file=sys.stderr)
    print("|---|---|---|---|---|---|---|---|---|---|", file=sys.stderr)
    for r in results:
        print(f"| {r['town']} | {r['ngeom']} | {r['drawn_geoms_median']:.0f} | {r['gray_fps']:.0f} | {r['gray_fps_2proc_total']:.0f} | "
              f"{r['label_fps']:.0f} | {r['label_fps_2proc_total']:.0f} | {r['physics_steps_per_s']:.0f} | "
              f"{r['wall_s_per_sim_s_1worker']:.1f} | {r['wall_s_per_sim_s_2workers']:.1f} |", file=sys.stderr)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"machine": platform.uname()._asdict(), "results": results}, fh, indent=1)


if __name__ == "__main__":
    main()
