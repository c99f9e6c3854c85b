"""Adaptive frame timing against fixed rates (issue 23): the same drive, events compared with a 2 kHz reference.

Per town, one sequence (town 5: the test area) is driven as ``eventsim render`` drives it
(``start_drive``: physics at 1 kHz, which the world's driver requires) and rendered at every
physics step and half-way between steps: the reference, 2 kHz. A half-step frame shows the state
half-way: the ego car's joints interpolated between the two steps (mj_differentiatePos /
mj_integratePos), traffic, pedestrians and lamps at the half-step time (their poses are functions
of time); the state is put back before the next step, so the drive is the same. Every timing a
render can make (frames on the physics steps) is then a subset of the reference's frames: fixed
1000 Hz every 2nd, 500 Hz every 4th, 250 Hz every 8th, adaptive timing the steps its clock
(:class:`eventsim.render.frame_clock.AdaptiveClock`, the render's own, ceiling the physics rate)
picks from those frames. ``--check BOUND`` renders 500 Hz and adaptive BOUND of the first town with
``render_sequence`` itself and checks that they are these subsets, byte for byte, on the same drive.

Each timing's frames are converted with the same seed, thresholds and options (noise off, the
convert defaults), and compared with the reference over the time every variant covers:

- frames: rendered over the sequence;
- ev/px ratio: events per pixel, divided by the reference's;
- count err: sum over pixels of |events - reference events|, over the reference's events;
- dt matched: mean |time difference| (microseconds) of a pixel's k-th event and the reference's
  k-th event of the same pixel (matched by count: one extra event early shifts the rest);
- dt nearest, p90: mean and 90th percentile of |time difference| from each event to the nearest
  event of the same pixel and polarity in the other stream, both ways (robust to a missing event);
- voxel err: relative L1 (sum |V - V_ref| / sum |V_ref|) of 5-bin voxel grids of 50 ms windows,
  not normalised (eventsim.voxel_grids).

Usage::

    echo 19 > /proc/self/autogroup; OMP_NUM_THREADS=1 .venv/bin/python perf/adaptive_timing.py \\
        --towns 1 2 3 5 --seconds 1 --resolution 256x128 --out /tmp/adaptive --check 0.1

The reference frames are kept in ``--out`` and reused; the table (markdown) and the rows (JSON) are written there.
"""

import argparse
import json
import logging
import time
from pathlib import Path

import numpy as np

from eventsim.convert.config import ConvertConfig
from eventsim.convert.sequence import simulate_frames
from eventsim.render.config import ADAPTIVE_DEFAULTS, RenderConfig
from eventsim.render.frame_clock import AdaptiveClock, adaptive_frame_steps, step_limits
from eventsim.voxel_grids import NUM_BINS, voxel_grids_by_time

# --- constants
SUBSTEPS = 2  # reference frames per physics step: 2 kHz
WINDOW_US = 50_000  # voxel-grid window
CONVERT_SEED = 12345  # one seed for every variant: the same contrast threshold C
INDEX = {1: 0, 2: 0, 3: 0, 5: 1}  # town 5: sequence 1, the test area
MASTER_SEED = 0


# --- metrics
def _ranks(pix: np.ndarray) -> np.ndarray:
    """The rank of each event among its pixel's events in time order (events sorted by time)."""
    order = np.argsort(pix, kind="stable")
    sorted_pix = pix[order]
    starts = np.flatnonzero(np.r_[True, sorted_pix[1:] != sorted_pix[:-1]])
    first = np.repeat(starts, np.diff(np.r_[starts, len(pix)]))
    ranks = np.empty(len(pix), np.int64)
    ranks[order] = np.arange(len(pix)) - first
    return ranks


def matched_time_errors(ev: dict, ref: dict, width: int) -> np.ndarray:
    """|t - t_ref| (us) of each pixel's k-th event against the reference's k-th event of the same pixel."""
    pa = ev["y"].astype(np.int64) * width + ev["x"]
    pb = ref["y"].astype(np.int64) * width + ref["x"]
    ka = pa * (1 << 32) + _ranks(pa)
    kb = pb * (1 << 32) + _ranks(pb)
    _, ia, ib = np.intersect1d(ka, kb, assume_unique=True, return_indices=True)
    return np.abs(ev["t"][ia] - ref["t"][ib])


def nearest_time_errors(ev: dict, ref: dict, width: int) -> np.ndarray:
    """|t - t'| (us) from each event of ``ev`` to the nearest event of ``ref`` of the same pixel and polarity
    (events with none there are left out: the count error has them)."""
    def keys(e: dict) -> np.ndarray:
        group = (e["y"].astype(np.int64) * width + e["x"]) * 2 + e["p"]
        return group * (1 << 32) + e["t"]

    ka, kb = keys(ev), np.sort(keys(ref))
    i = np.searchsorted(kb, ka)
    best = np.full(len(ka), np.iinfo(np.int64).max)
    for j in (i - 1, i):
        ok = (j >= 0) & (j < len(kb))
        cand = kb[np.clip(j, 0, max(len(kb) - 1, 0))] if len(kb) else np.zeros_like(ka)
        same = ok & ((cand >> 32) == (ka >> 32))
        best = np.where(same, np.minimum(best, np.abs(cand - ka)), best)
    return best[best < np.iinfo(np.int64).max]


def compare(ev: dict, ref: dict, *, width: int, height: int, t_end_us: int) -> dict[str, float]:
    """The metrics of the module docstring for events ``ev`` against ``ref``, both cut at ``t_end_us``."""
    pixels = width * height
    counts = [np.bincount(e["y"].astype(np.int64) * width + e["x"], minlength=pixels) for e in (ev, ref)]
    matched = matched_time_errors(ev, ref, width)
    nearest = np.concatenate([nearest_time_errors(ev, ref, width), nearest_time_errors(ref, ev, width)])
    edges = np.arange(0, t_end_us - WINDOW_US + 1, WINDOW_US, dtype=np.int64)
    grids = [voxel_grids_by_time(e["x"], e["y"], e["t"], e["p"], edges, height=height, width=width, num_bins=NUM_BINS,
                                 normalize=False) for e in (ev, ref)]
    n_ref = max(len(ref["t"]), 1)
    return {
        "ev_px": len(ev["t"]) / pixels,
        "ev_px_ratio": len(ev["t"]) / n_ref,
        "count_err": float(np.abs(counts[0] - counts[1]).sum() / n_ref),
        "dt_matched_us": float(matched.mean()) if len(matched) else 0.0,
        "dt_nearest_us": float(nearest.mean()) if len(nearest) else 0.0,
        "dt_nearest_p90_us": float(np.percentile(nearest, 90)) if len(nearest) else 0.0,
        "voxel_err": float(np.abs(grids[0] - grids[1]).sum() / max(np.abs(grids[1]).sum(), 1e-12)),
    }


def cut(ev: dict, t_end_us: int) -> dict:
    keep = ev["t"] < t_end_us
    return {k: ev[k][keep] for k in ("x", "y", "t", "p")}


# --- render
def render_reference(out: Path, town: int, cfg: RenderConfig) -> dict[str, np.ndarray]:
    """Frames (T, H, W) uint8 at every half physics step (the module docstring), their times, and the drive; cached in ``out``."""
    from eventsim.render.sequence import camera_renderer, start_drive  # first: it picks the GL platform before mujoco loads

    import mujoco

    from eventsim.formats.render_zarr import gray_of_rgb

    path = out / f"ref_town{town:02d}_{cfg.width}x{cfg.height}_{cfg.seconds:g}s.npz"
    if path.exists():
        return dict(np.load(path))
    start = time.process_time()
    scene, model, data, driver, _ = start_drive(town=town, index=INDEX[town], master_seed=MASTER_SEED, cfg=cfg)
    frames, positions, speeds = [], [], []
    half_us = cfg.step_us // SUBSTEPS
    qvel = np.zeros(model.nv)
    with camera_renderer(model, cfg, scene.weather) as renderer:
        for step in range(cfg.n_vehicle):
            if step:
                q0 = data.qpos.copy()
                driver.step()
                q1, t1 = data.qpos.copy(), data.time
                mujoco.mj_differentiatePos(model, qvel, 1.0, q0, q1)
                data.qpos[:] = q0
                mujoco.mj_integratePos(model, data.qpos, qvel, 0.5)
                data.time = t1 - half_us * 1e-6
                driver.sync_visuals()
                frames.append(renderer.gray(data))
                data.qpos[:], data.time = q1, t1
            state = driver.vehicle_state()
            positions.append(state["position"])
            speeds.append(state["speed"])
            driver.sync_visuals()
            # as render_sequence: the gray of a label frame is that of its rgb (the same pass)
            frames.append(gray_of_rgb(renderer.labels(data)[0]) if step % cfg.steps_per_label == 0 else renderer.gray(data))
    ref = {"frames": np.stack(frames), "t_us": np.arange(len(frames), dtype=np.int64) * half_us,
           "position": np.array(positions), "speed": np.array(speeds, np.float32), "weather": np.array(scene.weather["name"])}
    np.savez(path, **ref)
    logging.info("rendered the reference of town %d (%d frames) in %.0f s of CPU", town, len(frames), time.process_time() - start)
    return ref


# --- variants
def variants(frames: np.ndarray, steps_per_label: int, bounds: list[float], quantiles: list[float], floor_hz: float,
             physics_rate_hz: int, ceilings: list[float]) -> dict[str, np.ndarray]:
    """Name -> the indices into the reference's frames that each timing renders."""
    n = len(frames)
    whole = np.arange(0, n, SUBSTEPS)  # the frames on physics steps
    out = {"ref 2000 Hz": np.arange(n), "fixed 1000 Hz": whole, "fixed 500 Hz": whole[::2], "fixed 250 Hz": whole[::4]}
    for ceiling in ceilings:
        fewest, most = step_limits(physics_rate_hz, floor_hz, ceiling)
        for q in quantiles:
            for b in bounds:
                clock = AdaptiveClock(bound=b, fewest=fewest, most=most, steps_per_label=steps_per_label, last_step=len(whole) - 1,
                                      quantile=q)
                out[variant_name(b, q, ceiling)] = SUBSTEPS * adaptive_frame_steps(lambda s: frames[SUBSTEPS * s], clock)
    return out


def variant_name(bound: float, quantile: float, ceiling_hz: float) -> str:
    return f"adaptive {bound:g} q{quantile:g} <={ceiling_hz:g} Hz"


def measure_town(ref: dict[str, np.ndarray], town: int, cfg: RenderConfig, bounds: list[float], quantiles: list[float],
                 floor_hz: float, refractory_us: int, ceilings: list[float]) -> list[dict]:
    frames, t_us = ref["frames"], ref["t_us"]
    height, width = frames.shape[1:]
    config = ConvertConfig(refractory_us=refractory_us)
    picks = variants(frames, cfg.steps_per_label, bounds, quantiles, floor_hz, cfg.physics_rate_hz, ceilings)
    t_end = int(min(t_us[idx[-1]] for idx in picks.values()))  # the time every variant covers
    events = {name: cut(simulate_frames(frames[idx], t_us[idx], config=config, seed=CONVERT_SEED), t_end)
              for name, idx in picks.items()}
    rows = []
    for name, idx in picks.items():
        row = {"town": town, "weather": str(ref["weather"]), "variant": name, "frames": int(len(idx)), "refractory_us": refractory_us,
               "mean_speed_m_s": float(np.mean(ref["speed"]))}
        row |= compare(events[name], events["ref 2000 Hz"], width=width, height=height, t_end_us=t_end)
        rows.append(row)
    return rows


def check(out: Path, town: int, cfg: RenderConfig, bound: float, floor_hz: float, ceiling_hz: float) -> str:
    """Render 500 Hz and adaptive ``bound`` with render_sequence: they must be the reference's subsets on the same drive."""
    from eventsim.formats.manifest import sequence_key
    from eventsim.formats.render_zarr import open_render
    from eventsim.render.sequence import render_sequence

    ref = render_reference(out, town, cfg)
    frames = ref["frames"]
    lines = []
    for name, kw in (("fixed500", {"rate_hz": 500}),
                     ("adaptive", {"rate_hz": "adaptive", "adaptive_bound": bound, "adaptive_floor_hz": floor_hz,
                                   "adaptive_ceiling_hz": ceiling_hz})):
        variant = RenderConfig(**{**cfg.to_dict(), **kw})
        root = out / f"check_{name}"
        render_sequence(root=str(root), town=town, index=INDEX[town], master_seed=MASTER_SEED, config=variant.to_dict())
        g = open_render(root / sequence_key(town, INDEX[town]) / "render.zarr")
        idx = SUBSTEPS * (g["t_us"][:] // cfg.step_us)
        if variant.adaptive:
            q = variant.adaptive_quantile
            expected = variants(frames, cfg.steps_per_label, [bound], [q], floor_hz, cfg.physics_rate_hz,
                                [ceiling_hz])[variant_name(bound, q, ceiling_hz)]
        else:
            expected = np.arange(0, len(frames), 2 * SUBSTEPS)
        same_steps = np.array_equal(idx, expected)
        same_frames = same_steps and np.array_equal(g["intensity"][:], frames[idx])
        same_drive = np.array_equal(g["vehicle/position"][:], ref["position"])
        lines.append(f"check {name}: {len(idx)} frames; the subset's steps: {same_steps}; frames identical: {same_frames}; "
                     f"drive identical: {same_drive}")
    return "\n".join(lines)


def table(rows: list[dict]) -> str:
    head = ("| town | refr. µs | variant | frames | ev/px | ev/px ratio | count err | dt matched µs | dt nearest µs "
            "| dt nearest p90 µs | voxel err |")
    lines = [head, "|---" * (head.count("|") - 1) + "|"]
    for r in rows:
        lines.append(f"| {r['town']} ({r['weather']}, {r['mean_speed_m_s']:.1f} m/s) | {r['refractory_us']} | {r['variant']} | "
                     f"{r['frames']} | {r['ev_px']:.2f} | {r['ev_px_ratio']:.3f} | {r['count_err']:.3f} | {r['dt_matched_us']:.0f} | "
                     f"{r['dt_nearest_us']:.0f} | {r['dt_nearest_p90_us']:.0f} | {r['voxel_err']:.3f} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--towns", type=int, nargs="+", default=[1, 2, 3, 5])
    parser.add_argument("--seconds", type=float, default=1.0)
    parser.add_argument("--resolution", default="256x128")
    parser.add_argument("--bounds", type=float, nargs="+", default=[0.1, 0.2, 0.4, 0.8, 1.6])
    parser.add_argument("--quantiles", type=float, nargs="+", default=[ADAPTIVE_DEFAULTS["adaptive_quantile"]])
    parser.add_argument("--floor", type=float, default=ADAPTIVE_DEFAULTS["adaptive_floor_hz"], help="adaptive floor, Hz")
    parser.add_argument("--ceilings", type=float, nargs="+", default=[1000.0, 500.0], help="adaptive ceilings, Hz")
    parser.add_argument("--refractory-us", type=int, nargs="+", default=[ConvertConfig.refractory_us],
                        help="refractory periods to convert with (0: none, so that only the timing differs)")
    parser.add_argument("--out", type=Path, default=Path("/tmp/adaptive_timing"))
    parser.add_argument("--check", type=float, default=None, metavar="BOUND",
                        help="render 500 Hz and adaptive BOUND of the first town with render_sequence and compare")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    width, height = (int(v) for v in args.resolution.split("x"))
    args.out.mkdir(parents=True, exist_ok=True)
    cfg = RenderConfig(seconds=args.seconds, width=width, height=height, rate_hz=1000)  # the render defaults otherwise

    rows = []
    for town in args.towns:
        ref = render_reference(args.out, town, cfg)
        for refractory in args.refractory_us:
            start = time.process_time()
            town_rows = measure_town(ref, town, cfg, args.bounds, args.quantiles, args.floor, refractory, args.ceilings)
            logging.info("town %d, refractory %d us, measured in %.0f s of CPU\n%s", town, refractory, time.process_time() - start,
                         table(town_rows))
            rows += town_rows
    text = table(rows)
    if args.check is not None:
        text += "\n\n" + check(args.out, args.towns[0], cfg, args.check, args.floor, args.ceilings[-1])
    (args.out / "rows.json").write_text(json.dumps(rows, indent=1))
    (args.out / "table.md").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
