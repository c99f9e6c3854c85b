"""Adaptive frame timing (`eventsim render --rate adaptive`): the rule alone, on synthetic scenes with known motion, end to end.

The rule (eventsim.render.frame_clock) on its own; the bound held between the frames it picks
of a rendered soft edge moving at constant speed; the events of a rendered sharp bar against its
analytic crossing times; the settings' checks; and a town rendered with it through the command
line (its files read, validated, converted and described as any other).
"""

import json

import mujoco
import numpy as np
import pytest
from click.testing import CliRunner
from conftest import needs_gl
from render_scenes import bar_scene

from eventsim.cli import main
from eventsim.convert import convert_dataset
from eventsim.convert.config import ConvertConfig
from eventsim.convert.esim import log_lut
from eventsim.convert.sequence import simulate_frames
from eventsim.errors import ConfigError
from eventsim.formats.events_h5 import EventsReader
from eventsim.formats.render_zarr import open_render
from eventsim.render.config import ADAPTIVE_DEFAULTS, RenderConfig, recorded_render_config
from eventsim.render.frame_clock import (LOG_EPS, MAX_GROWTH, AdaptiveClock, FixedClock, adaptive_frame_steps, change_rate,
                                         log_table, next_frame_step, next_interval_steps, step_limits)
from scenes import SKY_CLASS

# --- the rule alone


def test_log_mapping_is_the_converters_default():
    assert LOG_EPS == ConvertConfig().log_eps
    np.testing.assert_array_equal(log_table(), log_lut(ConvertConfig().log_eps, ConvertConfig().intensity_encoding))


def test_change_rate_is_the_quantile_of_the_log_change_per_step():
    lut = log_table()
    prev = np.full((10, 100), 100, np.uint8)
    gray = prev.copy()
    gray[0, :3] = 200  # 3 of 1000 pixels change by log(200/100)-ish
    big = lut[200] - lut[100]
    assert change_rate(prev, gray, 4, quantile=1.0, lut=lut) == pytest.approx(big / 4)
    assert change_rate(prev, gray, 4, quantile=0.998, lut=lut) == pytest.approx(big / 4)  # the 3rd largest
    assert change_rate(prev, gray, 4, quantile=0.997, lut=lut) == 0.0  # the 4th largest: unchanged


def test_step_limits_keep_the_rate_within_floor_and_ceiling():
    assert step_limits(1000, 50, 1000) == (1, 20)
    assert step_limits(1000, 300, 400) == (3, 3)  # 400 Hz -> 3 steps (333 Hz), 300 Hz -> 3 steps
    assert step_limits(1000, 1000, 1000) == (1, 1)
    fewest, most = step_limits(1000, 30, 700)
    assert 1000 / fewest <= 700 and 1000 / most >= 30


def test_next_interval_is_bound_over_rate_rounded_down_grown_at_most_twice_and_clipped():
    kw = dict(bound=0.1, fewest=2, most=20)
    assert next_interval_steps(0.01, 10, **kw) == 10  # 0.1 / 0.01
    assert next_interval_steps(0.03, 10, **kw) == 3  # floor(3.33)
    assert next_interval_steps(0.3, 10, **kw) == 2  # below the ceiling's interval
    assert next_interval_steps(0.001, 10, **kw) == 20  # beyond the floor's
    assert next_interval_steps(0.001, 3, **kw) == int(MAX_GROWTH * 3)  # grows at most twice per frame
    assert next_interval_steps(0.0, 4, **kw) == 8  # nothing changed: as long as growth allows


def test_next_frame_is_cut_short_at_label_times_and_the_last_step():
    assert next_frame_step(0, 7, steps_per_label=40, last_step=199) == 7
    assert next_frame_step(35, 7, steps_per_label=40, last_step=199) == 40
    assert next_frame_step(40, 7, steps_per_label=40, last_step=199) == 47
    assert next_frame_step(195, 20, steps_per_label=40, last_step=199) == 199


def _ramp_frames(n_steps: int, rate_per_step: float, still_after: int) -> list[np.ndarray]:
    """Frames whose log intensity rises by ``rate_per_step`` each step (from gray 40) until ``still_after``, then holds."""
    lut = log_table()
    frames = []
    for s in range(n_steps):
        level = lut[40] + rate_per_step * min(s, still_after) + np.linspace(0, 0.3, 64)[None, :]  # a gradient along x
        target = np.exp(level) - LOG_EPS
        frames.append(np.clip(np.round(255 * target), 0, 255).astype(np.uint8).repeat(4, axis=0))
    return frames


def test_adaptive_clock_frames_increase_hold_the_bound_keep_labels_and_the_limits():
    n, bound, per_label, moves = 300, 0.1, 40, 150
    frames = _ramp_frames(n, rate_per_step=0.01, still_after=moves)  # 0.1 log units per 10 steps, then still
    clock = AdaptiveClock(bound=bound, fewest=2, most=25, steps_per_label=per_label, last_step=n - 1, quantile=1.0)
    steps = adaptive_frame_steps(lambda s: frames[s], clock)
    assert steps[0] == 0 and steps[-1] == n - 1 and np.all(np.diff(steps) > 0)
    assert set(range(0, n, per_label)) <= set(steps.tolist())  # every label time is a frame time
    dt = np.diff(steps)
    forced = np.isin(steps[1:], np.r_[np.arange(0, n, per_label), n - 1])
    assert np.all(dt[~forced] >= 2) and np.all(dt <= 25)  # ceiling and floor, except where a forced frame cuts short
    lut = log_table()
    change = np.array([np.abs(lut[frames[b]].astype(float) - lut[frames[a]]).max() for a, b in zip(steps[:-1], steps[1:])])
    # while it moves, after the first interval: at most the bound, plus the rounding of the stored gray (one
    # level at gray 40 is 0.025 log units; the rule sees the rounding too, and reads the rate a little high)
    moving = steps[1:] <= moves
    assert np.all(change[1:][moving[1:]] <= bound + 0.03)
    assert 7 <= np.median(dt[moving]) <= 10  # about bound / rate = 10 steps
    assert np.max(dt[steps[:-1] > moves + 10]) == 25  # still: the intervals grow to the floor's


def test_fixed_clock_is_every_nth_step():
    clock = FixedClock(steps_per_frame=2, last_step=8)
    steps = adaptive_frame_steps(lambda s: np.zeros((2, 2), np.uint8), clock)
    np.testing.assert_array_equal(steps, [0, 2, 4, 6, 8])


def test_clock_refuses_a_frame_off_its_schedule():
    clock = AdaptiveClock(bound=0.1, fewest=1, most=10, steps_per_label=40, last_step=99)
    with pytest.raises(ValueError, match="expected the clock's step 0"):
        clock.rendered(3, np.zeros((2, 2), np.uint8))


# --- settings


def test_adaptive_settings_resolve_to_defaults_and_are_recorded():
    cfg = RenderConfig(rate_hz="adaptive", seconds=0.2)
    d = cfg.to_dict()
    assert d["rate_hz"] == "adaptive" and d["adaptive_ceiling_hz"] == 1000.0
    assert {k: d[k] for k in ADAPTIVE_DEFAULTS} == ADAPTIVE_DEFAULTS
    assert RenderConfig.from_dict(json.loads(json.dumps(d))) == cfg
    assert cfg.n_labels == 5 and cfg.steps_per_label == 40 and cfg.last_frame_step == 199
    assert cfg.frame_step_limits == (1, 20) and cfg.n_frames <= cfg.n_vehicle


def test_old_configs_without_the_fields_read_as_fixed():
    old = RenderConfig(seconds=0.2).to_dict()
    for name in ("adaptive_bound", "adaptive_floor_hz", "adaptive_ceiling_hz", "adaptive_quantile"):
        assert old.pop(name) is None
    cfg = RenderConfig.from_dict(old)
    assert not cfg.adaptive and cfg.steps_per_frame == 2
    assert recorded_render_config(old) == cfg.to_dict()  # a file written before them stays up to date


@pytest.mark.parametrize("kw, message", [
    ({"adaptive_floor_hz": 600, "adaptive_ceiling_hz": 500}, "--adaptive-floor 600 Hz is above --adaptive-ceiling 500 Hz"),
    ({"adaptive_ceiling_hz": 2000}, "--adaptive-ceiling must be at most the physics rate 1000 Hz"),
    ({"adaptive_bound": 0}, r"--adaptive-bound must be a number in \(0, 10\]"),
    ({"adaptive_bound": -0.1}, r"--adaptive-bound must be a number in \(0, 10\]"),
    ({"adaptive_floor_hz": float("nan")}, "--adaptive-floor must be a number"),
    ({"label_rate_hz": 3}, "--label-rate must divide the physics rate 1000 Hz with --rate adaptive"),
])
def test_bad_adaptive_settings_are_one_config_error(kw, message):
    with pytest.raises(ConfigError, match=message):
        RenderConfig(rate_hz="adaptive", seconds=0.2, **kw)


def test_adaptive_settings_with_a_fixed_rate_or_an_unknown_rate_are_refused():
    with pytest.raises(ConfigError, match="--adaptive-bound: settings of adaptive frame timing, used only with --rate adaptive"):
        RenderConfig(rate_hz=500, adaptive_bound=0.2)
    with pytest.raises(ConfigError, match="--rate must be a whole number of Hz or 'adaptive'"):
        RenderConfig(rate_hz="fast")


def test_command_line_reports_bad_adaptive_settings_in_one_line(tmp_path):
    res = CliRunner().invoke(main, ["render", "--town", "1", "--out", str(tmp_path), "--rate", "adaptive", "--adaptive-floor", "600",
                                    "--adaptive-ceiling", "500"])
    assert res.exit_code == 2 and "--adaptive-floor 600 Hz is above --adaptive-ceiling 500 Hz" in res.output
    res = CliRunner().invoke(main, ["render", "--town", "1", "--out", str(tmp_path), "--rate", "often"])
    assert res.exit_code == 2 and "'adaptive'" in res.output
    res = CliRunner().invoke(main, ["render", "--town", "1", "--out", str(tmp_path), "--adaptive-bound", "0.2"])
    assert res.exit_code == 2 and "used only with --rate adaptive" in res.output
    assert not any(tmp_path.iterdir())


# --- synthetic scenes with known motion (tests/render_scenes.py: bar_scene)

W, H, S = 64, 8, 4  # image, supersampling
PX_M = 3.99 / (W / 2)  # one pixel at the bar's distance, metres (fx = W / 2 at 90 degrees)
SPEED_PX_MS = 0.4713  # px per ms; neither it nor the soft edge's step is a multiple of the subsample spacing (ties)


def _render_moving(steps_cfg, u0_px: float, clock, travel_px=lambda step: SPEED_PX_MS * step) -> tuple[np.ndarray, np.ndarray]:
    """The frames ``clock`` picks of bar_scene(steps_cfg) with its edge at u0_px + travel_px(step), one step a ms: (frames, steps)."""
    from eventsim.render.renderer import CameraRenderer

    model, classes = bar_scene(width=W, height=H, steps=steps_cfg)
    data = mujoco.MjData(model)
    y0 = -(u0_px - W / 2) * PX_M

    with CameraRenderer(model, "cam", W, H, max_depth_m=1000.0, class_of_geom=classes, sky_class=SKY_CLASS, supersample=S) as r:
        def gray(step: int) -> np.ndarray:
            data.mocap_pos[0] = [0.0, y0 - travel_px(step) * PX_M, 0.0]
            mujoco.mj_kinematics(model, data)
            mujoco.mj_camlight(model, data)
            return r.gray(data)

        frames, steps = [], []
        step = clock.next_step
        while step is not None:
            frames.append(gray(step))
            steps.append(step)
            step = clock.rendered(step, frames[-1])
    return np.array(frames), np.array(steps)


@needs_gl
def test_bound_held_between_consecutive_frames_of_a_soft_edge_moving_at_constant_speed():
    # 128 boxes from gray 0.75 to 0.25 in even log steps, 0.237 px each: a log-linear ramp 30 px wide, moving right
    ramp = tuple((i * 0.2371 * PX_M, 0.75 * (0.25 / 0.75) ** (i / 127)) for i in range(128))
    bound, n = 0.1, 200
    clock = AdaptiveClock(bound=bound, fewest=1, most=20, steps_per_label=40, last_step=n - 1, quantile=1.0)
    frames, steps = _render_moving(ramp, 40.0, clock)
    lut = log_table()
    change = np.abs(np.diff(lut[frames], axis=0)).reshape(len(frames) - 1, -1).max(axis=1)
    assert np.all(np.diff(steps) > 0) and steps[-1] == n - 1
    # the largest change between two frames: at most the bound, plus one gray level at the ramp's dark end
    # (gray 57: log(58 / 57) = 0.017), the rounding of the stored gray; all but the first interval, which is
    # at the ceiling (one step) before two frames tell the rate
    assert np.diff(steps)[0] == 1 and change[1:].max() <= bound + 0.02, (change.round(3), np.diff(steps))
    assert len(steps) < n / 3  # it did not just render every step
    assert np.diff(steps)[-1] >= 10  # once the ramp has left the view nothing changes and the intervals grow


@needs_gl
def test_events_of_an_adaptive_render_of_a_moving_bar_match_the_analytic_crossings():
    # a sharp dark bar (gray 0.1 on the 0.8 wall) from column 2 to the right at SPEED_PX_MS, standing still from 50 to
    # 90 ms (so the intervals grow while nothing changes, and the move after it starts inside a long one)
    n, c, stop, go = 160, 0.2, 50, 90

    def travel_px(step: float) -> float:
        return SPEED_PX_MS * (min(step, stop) + max(0, step - go))

    def time_at_px(px: np.ndarray) -> np.ndarray:  # the inverse of travel_px, ms (at the stop: the end of the move)
        return np.where(px <= SPEED_PX_MS * stop, px / SPEED_PX_MS, px / SPEED_PX_MS + go - stop)

    clock = AdaptiveClock(bound=0.2, fewest=1, most=20, steps_per_label=40, last_step=n - 1, quantile=1.0)
    frames, steps = _render_moving(((0.0, 0.1),), 2.0, clock, travel_px)
    assert np.diff(steps).max() >= 8  # the clock did slow down while the bar stood still
    t_us = steps * 1000
    ev = simulate_frames(frames, t_us, config=ConvertConfig(threshold_range=(c, c), refractory_us=0), seed=0)
    lut = log_table()
    assert not np.any(ev["p"] == 1)  # bright to dark only
    first, last = lut[frames[0, 0]], lut[frames[-1, 0]]  # (W,) every row alike
    cols = np.flatnonzero((np.arange(W) >= 2) & (np.arange(W) + 1 <= 2.0 + travel_px(steps[-1])))  # wholly crossed
    bright, dark = frames[0, 0].astype(float), frames[-1, 0].astype(float)
    assert len(cols) > 50 and np.all(bright[cols] > 150) and np.all(dark[cols] < 40)
    errors = []
    for u in cols:
        k = np.arange(1, int(np.floor((first[u] - last[u]) / c)) + 1)
        for row in range(H):
            mine = np.sort(ev["t"][(ev["x"] == u) & (ev["y"] == row)])
            assert len(mine) == len(k), (u, row)  # every level from the bright to the dark gray, once
        # analytic: the pixel's gray is the bright one and the dark one mixed by the share of its width the
        # bar covers (box filter), which grows linearly while the edge crosses the column [u, u + 1)
        gray = 255 * (np.exp(first[u] - k * c) - LOG_EPS)
        share = (bright[u] - gray) / (bright[u] - dark[u])
        travelled = u + share - 2.0  # where the edge is at each crossing, px from its start
        t_analytic = time_at_px(travelled) * 1000
        mine = np.sort(ev["t"][(ev["x"] == u) & (ev["y"] == H // 2)])
        # tolerance: the 4x4 samples make the gray a staircase, stepping as the edge passes a sample's centre,
        # up to 1/4 px from where the box filter has the crossing (and the rounding of the gray may move a level
        # to the next step); the converter then spreads a step over the frame interval it falls in. So each event
        # lies between the frame at or before the edge is one sample short of the analytic position and the frame
        # at or after it is one sample past it (near the stop, 1/4 px is the whole stop).
        early = np.maximum(np.searchsorted(t_us, time_at_px(travelled - 1 / S) * 1000, side="right") - 1, 0)
        late = np.minimum(np.searchsorted(t_us, time_at_px(travelled + 1 / S) * 1000, side="left"), len(t_us) - 1)
        assert np.all((t_us[early] <= mine) & (mine <= t_us[late])), (u, mine - t_analytic)
        errors += list(mine - t_analytic)
    sample_us = 1000 / (S * SPEED_PX_MS)  # the edge's time to pass one sample while it moves, 530 us
    assert np.median(np.abs(errors)) < 0.5 * sample_us  # the typical event: within half a sample's crossing time


# --- a town, end to end


@needs_gl
def test_adaptive_render_of_a_town_reads_validates_converts_and_describes(tmp_path):
    base = ["render", "--town", "1", "--out", str(tmp_path), "--resolution", "64x32", "--seconds", "0.2", "--lead-in", "0.5",
            "--lead-in-spread", "0", "--events", "--keep-frames"]
    args = base + ["--rate", "adaptive", "--adaptive-bound", "0.2"]
    res = CliRunner().invoke(main, args, catch_exceptions=False)
    assert res.exit_code == 0, res.output
    path = tmp_path / "town01/seq_0000/render.zarr"
    g = open_render(path)
    t, lt = g["t_us"][:], g["label_t_us"][:]
    assert t[0] == 0 and t[-1] == 199_000 and np.all(np.diff(t) > 0) and np.all(t % 1000 == 0)
    np.testing.assert_array_equal(lt, np.arange(5) * 40_000)  # the fixed 25 Hz label grid, a subset of t_us
    assert g["intensity"].shape[0] == len(t) < 200
    assert g["vehicle/t_us"].shape == (200,) and g["actors/pose"].shape[0] == 200  # fixed rates
    assert g.attrs["render_rate_hz"] == "adaptive" and g.attrs["config"]["adaptive_bound"] == 0.2
    timing = g.attrs["frame_timing"]
    assert (timing["bound_log"], timing["floor_hz"], timing["ceiling_hz"]) == (0.2, ADAPTIVE_DEFAULTS["adaptive_floor_hz"], 1000.0)
    # the fused events are those of converting the kept frames
    with EventsReader(tmp_path / "town01/seq_0000/events.h5") as reader:
        fused, seed = reader.slice(), int(reader.attrs["seed"])
    again = simulate_frames(g["intensity"][:], t, config=ConvertConfig(), seed=seed)
    for key in ("x", "y", "t", "p"):
        np.testing.assert_array_equal(fused[key], again[key])
    assert convert_dataset(tmp_path, ConvertConfig(), progress=False).skipped == ("town01/seq_0000",)  # up to date
    res = CliRunner().invoke(main, ["validate", str(tmp_path)], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(main, ["info", str(tmp_path)], catch_exceptions=False)
    assert res.exit_code == 0 and f"{len(t)} frames @ adaptive, mean" in res.output and "0.20 s" in res.output, res.output
    # a rerun with the same settings finds it finished; the same settings but a fixed rate refuse it
    res = CliRunner().invoke(main, args, catch_exceptions=False)
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(main, base)
    assert res.exit_code == 2 and "exists with other settings" in res.output
