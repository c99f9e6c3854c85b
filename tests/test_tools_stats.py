"""``eventsim info --stats``: which event counts for which class, on hand-made datasets with known counts,
and against a plain per-event reference on random ones."""

import json

import numpy as np
import pytest

from eventsim.formats.events_h5 import write_events
from eventsim.formats.manifest import load_manifest, record_file, save_manifest, sequence_key
from eventsim.formats.render_zarr import VEHICLE_FIELDS, RenderWriter
from eventsim.tools.dataset import find_sequences
from eventsim.tools.stats import DEPTH_BINS, DEPTH_EDGES_M, STEADY_SKY_MARGIN_PX, dataset_stats, sequence_counts
from scenes import CLASSES, town_split
from test_tools_common import run_cli

RATE, LABEL_RATE = 500, 25
ROAD, BUILDING, SKY = 7, 1, 13


def write_labelled(root, town, index, semantic, depth, *, events=None, weather="clear_noon", width=None):
    """A sequence whose label frame k is ``semantic[k]``, ``depth[k]`` at k x 40 ms, gray frames all 0, and ``events`` (or none)."""
    n_labels, height, width = semantic.shape
    step = RATE // LABEL_RATE
    n_frames = (n_labels - 1) * step + 1
    attrs = {"town": town, "sequence": index, "split": town_split(town, index), "seed": 0, "master_seed": 0,
             "render_rate_hz": RATE, "label_rate_hz": LABEL_RATE, "physics_rate_hz": 1000,
             "camera": {"width": width, "height": height}, "max_depth_m": 1000.0, "weather": {"name": weather}}
    key = sequence_key(town, index)
    with RenderWriter(root / key / "render.zarr", height=height, width=width, n_frames=n_frames, n_labels=n_labels, n_vehicle=1,
                      attrs=attrs) as w:
        for k in range(n_frames):
            t = k * 1_000_000 // RATE
            w.add_frame(t, np.zeros((height, width), np.uint8))
            if k % step == 0:
                n = k // step
                w.add_label(t, np.zeros((height, width, 3), np.uint8), depth[n].astype(np.float32), semantic[n].astype(np.uint8))
        w.add_vehicle(0, {name: np.zeros(shape, dtype) for name, (dtype, shape) in VEHICLE_FIELDS.items()})
    manifest = load_manifest(root)
    record_file(manifest, root, key, "render.zarr", {"town": town, "index": index})
    if events is not None:
        write_events(root / key / "events.h5", events, width=width, height=height, attrs={"seed": 0})
        record_file(manifest, root, key, "events.h5", {})
    save_manifest(root, manifest)


def _events(rows):
    """Events from (t_us, x, y) rows, in time order."""
    t, x, y = np.array(rows, np.int64).T
    return {"t": t, "x": x.astype(np.uint16), "y": y.astype(np.uint16), "p": np.ones(len(t), np.uint8)}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """Town 1: 3 labels of 2 x 4 pixels with 7 events placed on the window edges; town 2: no events, fog."""
    root = tmp_path_factory.mktemp("stats") / "DATA"
    sem = np.full((3, 2, 4), ROAD)
    sem[1, 0, 0] = BUILDING
    sem[2] = BUILDING
    sem[0] = SKY  # label 0 stands for no window: never counted
    depth = np.full((3, 2, 4), 5.0)
    depth[1] = [[5.0, 10.0, 50.0, 250.0], [500.0, 1000.0, 1000.0, 999.9]]
    depth[2] = 1000.0
    events = _events([
        (0, 0, 0),          # t <= t(0): outside every window
        (1, 0, 0),          # window 1 (0, 40000]: label 1's building pixel
        (40000, 1, 0),      # exactly t(1): still window 1, road
        (40001, 1, 0),      # window 2: building
        (60000, 2, 1), (60000, 2, 1),
        (80000, 2, 1),      # exactly t(2): window 2, building
    ])
    write_labelled(root, 1, 0, sem, depth, events=events)
    sem2 = np.full((2, 2, 4), ROAD)
    write_labelled(root, 2, 0, sem2, np.full((2, 2, 4), 20.0), weather="fog")
    return root


def test_an_event_counts_for_the_label_at_or_after_it(tiny):
    g = dataset_stats(find_sequences(tiny))["groups"]["town01"]
    road, building = g["classes"]["road"], g["classes"]["building"]
    # window 1: building 1 pixel (1 event), road 7 (1 event, at t(1)); window 2: building 8 pixels, 4 events on 2 pixels
    assert (building["pixel_windows"], building["events"]) == (9, 5)
    assert (road["pixel_windows"], road["events"]) == (7, 1)
    assert building["events_per_pixel_s"] == pytest.approx(5 / (9 * 0.04))
    assert road["events_per_pixel_s"] == pytest.approx(1 / (7 * 0.04))
    assert building["no_event_share"] == pytest.approx(6 / 9)  # (0,0) fired in window 1; (1,0), (2,1) in window 2
    assert road["no_event_share"] == pytest.approx(6 / 7)
    assert "sky" not in g["classes"]  # label 0's sky stands for no window
    assert (g["events"], g["events_outside"]) == (6, 1)
    assert g["road_to_building"] == pytest.approx((1 / 7) / (5 / 9))
    assert g["window_ms"] == [40.0] and g["seconds"] == pytest.approx(0.08)


def test_depth_bins_edges_and_sky(tiny):
    g = dataset_stats(find_sequences(tiny))["groups"]["town01"]
    # label 1: 5 | 10 | 50 | - | 250, 500, 999.9 | 1000, 1000; label 2: 8 x sky (label 0 not counted)
    expect = np.array([1, 1, 1, 0, 3, 2 + 8]) / 16
    assert [g["depth_share"][b] for b in DEPTH_BINS] == pytest.approx(list(expect))
    assert [g["depth_share_non_sky"][b] for b in DEPTH_BINS[:-1]] == pytest.approx([1 / 6, 1 / 6, 1 / 6, 0, 3 / 6])
    assert g["far_share_non_sky_clear"] == pytest.approx(3 / 6)


def test_groups_add_counts_and_a_sequence_without_events_gives_labels_only(tiny):
    groups = dataset_stats(find_sequences(tiny))["groups"]
    assert list(groups) == ["town01", "town02", "all"]
    t2, total = groups["town02"], groups["all"]
    assert t2["sequences_with_events"] == 0 and t2["classes"]["road"]["events_per_pixel_s"] is None
    assert t2["depth_share"]["10-30"] == 1.0 and t2["far_share_non_sky_clear"] is None  # fog only
    assert total["presets"] == {"clear_noon": 1, "fog": 1}
    assert total["classes"]["road"]["pixel_windows"] == 7 + 8
    # the event figures of "all" come from the sequences with events only
    assert total["classes"]["road"]["events_per_pixel_s"] == pytest.approx(1 / (7 * 0.04))
    assert total["classes"]["road"]["pixel_share"] == pytest.approx(15 / 24)


def _reference(semantic, label_t, events, n_ids=256):
    """Per class: events, pixel-windows, silent pixel-windows, by a loop over events and windows (slow, plain)."""
    ev = np.zeros(n_ids, np.int64)
    pix = np.zeros(n_ids, np.int64)
    silent = np.zeros(n_ids, np.int64)
    fired = [set() for _ in label_t]
    for t, x, y in zip(events["t"], events["x"], events["y"]):
        n = next((k for k, tl in enumerate(label_t) if tl >= t), None)  # nearest label at or after t
        if n is None or n == 0:
            continue
        ev[semantic[n, y, x]] += 1
        fired[n].add((int(y), int(x)))
    for n in range(1, len(label_t)):
        for y in range(semantic.shape[1]):
            for x in range(semantic.shape[2]):
                c = semantic[n, y, x]
                pix[c] += 1
                silent[c] += (y, x) not in fired[n]
    return ev, pix, silent


def test_random_sequence_matches_a_per_event_reference(tmp_path):
    rng = np.random.default_rng(5)
    n_labels, h, w = 13, 5, 7  # 13 labels: more than one read of label frames (5 at a time)
    sem = rng.choice([ROAD, BUILDING, SKY, 5], size=(n_labels, h, w))
    label_t = np.arange(n_labels) * 40_000
    n = 4000
    events = {"t": np.sort(rng.integers(0, label_t[-1] + 3, n)), "x": rng.integers(0, w, n).astype(np.uint16),
              "y": rng.integers(0, h, n).astype(np.uint16), "p": np.zeros(n, np.uint8)}
    events["t"][:40] = label_t[rng.integers(0, n_labels, 40)]  # many on the window edges
    events["t"].sort()
    write_labelled(tmp_path, 3, 0, sem, np.full(sem.shape, 3.0), events=events)
    counts = sequence_counts(find_sequences(tmp_path)[0])
    ev, pix, silent = _reference(sem, label_t, events)
    np.testing.assert_array_equal(counts.events, ev)
    np.testing.assert_array_equal(counts.event_pixels, pix)
    np.testing.assert_array_equal(counts.silent, silent)
    assert counts.events_outside == n - ev.sum()
    np.testing.assert_array_equal(counts.pixel_us, pix * 40_000)


def test_class_names_come_from_scenes(tiny):
    names = set(dataset_stats(find_sequences(tiny))["groups"]["all"]["classes"])
    assert names == {CLASSES[ROAD], CLASSES[BUILDING]}
    assert DEPTH_EDGES_M == (10.0, 30.0, 100.0, 250.0)


def test_info_stats_command_json_and_table(tiny):
    code, out = run_cli("info", "--stats", "--json", tiny)
    assert code == 0
    stats = json.loads(out)["stats"]
    assert stats["groups"]["town01"]["classes"]["building"]["events"] == 5
    code, out = run_cli("info", "--stats", tiny)
    assert code == 0
    assert "| road | 43.8% | 16.7% | 3.57 | 85.7% |" in out  # town01: 7 of 16 pixel-windows, 1 of 6 events
    assert "| town01 | 6.25% | 6.25% | 6.25% | 0.00% | 18.75% | 62.50% | 50.00% |" in out
    code, out = run_cli("info", tiny)
    assert "events/pixel/s" not in out


def test_each_sequence_has_its_own_figures_and_groups_pool_them(tiny):
    stats = dataset_stats(find_sequences(tiny))
    assert list(stats["sequences"]) == ["town01/seq_0000", "town02/seq_0000"]
    assert stats["sequences"]["town01/seq_0000"]["classes"] == stats["groups"]["town01"]["classes"]
    assert stats["sequences"]["town02/seq_0000"]["presets"] == {"fog": 1}


def _open_sky_reference(sem, margin):
    """Plain loops: sky pixels whose every neighbour within ``margin`` (chessboard; outside the image counts as sky) is sky."""
    h, w = sem.shape
    out = np.zeros((h, w), bool)
    for y in range(h):
        for x in range(w):
            out[y, x] = all(sem[j, i] == SKY for j in range(max(0, y - margin), min(h, y + margin + 1))
                            for i in range(max(0, x - margin), min(w, x + margin + 1)))
    return out


def test_steady_sky_counts_only_open_sky_through_the_window(tmp_path):
    # 6 x 10 pixels, labels at 0, 40, 80 ms: a building block in the lower left that shrinks in
    # window 2 (an edge swept off the pixels of column 3), sky elsewhere
    sem = np.full((3, 6, 10), SKY)
    sem[:2, 3:, :4] = BUILDING
    sem[2, 3:, :3] = BUILDING
    events = _events([(10000, 9, 0), (10000, 6, 2), (50000, 3, 3), (50000, 9, 5), (60000, 5, 1), (70000, 0, 5)])
    write_labelled(tmp_path / "D", 1, 0, sem, np.full(sem.shape, 5.0), events=events)
    g = dataset_stats(find_sequences(tmp_path / "D"))["groups"]["all"]
    windows = [(sem[0], sem[1], events["t"] <= 40000), (sem[1], sem[2], events["t"] > 40000)]
    steady_px = steady_ev = 0
    for before, after, in_window in windows:
        steady = _open_sky_reference(before, STEADY_SKY_MARGIN_PX) & _open_sky_reference(after, STEADY_SKY_MARGIN_PX)
        steady_px += steady.sum()
        steady_ev += steady[events["y"][in_window], events["x"][in_window]].sum()
    assert 0 < steady_ev < 6 and steady_px < (sem[1:] == SKY).sum()  # the case tells the two apart
    assert g["steady_sky_events_per_pixel_s"] == pytest.approx(steady_ev / (steady_px * 0.04))
    sky_events = sum(int(after[events["y"][w], events["x"][w]].__eq__(SKY).sum()) for _, after, w in windows)
    assert g["classes"]["sky"]["events_per_pixel_s"] == pytest.approx(sky_events / ((sem[1:] == SKY).sum() * 0.04))
