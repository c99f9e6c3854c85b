"""events.h5: round trip, DSEC's reader conventions, time-window slicing, bad files."""

import h5py
import hdf5plugin  # noqa: F401  (registers the Blosc filter for plain h5py reads)
import numpy as np
import pytest

from eventsim import read_events
from eventsim.errors import FormatError
from eventsim.formats.events_h5 import (
    EVENT_FIELDS,
    EVENTS_FORMAT,
    EVENTS_SCHEMA,
    EventsReader,
    EventsWriter,
    format_tag,
    partial_path,
    write_events,
)


def sample(n=50_000, seed=0, t0=1_000_000, span=2_000_000):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(t0, t0 + span, n))
    t[100:140] = t[100]  # equal times
    t = np.sort(t)
    return {"x": rng.integers(0, 64, n).astype(np.uint16), "y": rng.integers(0, 48, n).astype(np.uint16), "t": t, "p": rng.integers(0, 2, n).astype(np.uint8)}


def test_round_trip_in_appends_and_dsec_layout(tmp_path):
    ev = sample()
    path = tmp_path / "events.h5"
    with EventsWriter(path, width=64, height=48, t_offset_us=900_000, attrs={"seed": 7, "contrast_threshold_pos": 0.2}) as w:
        for s in range(0, len(ev["t"]), 7_777):
            w.append(*(ev[k][s : s + 7_777] for k in "xytp"))
        assert not path.exists() and partial_path(path).exists()
    assert path.exists() and not partial_path(path).exists()
    with h5py.File(path, "r") as f:  # as DSEC's own scripts read it
        assert f["events/x"].dtype == np.uint16 and f["events/y"].dtype == np.uint16
        assert f["events/t"].dtype == np.uint32 and f["events/p"].dtype == np.uint8
        assert f["ms_to_idx"].dtype == np.uint64 and f["t_offset"].dtype == np.int64 and f["t_offset"].shape == ()
        assert f["events/t"].id.get_create_plist().get_filter(0)[0] == 32001  # Blosc (zstd inside)
        t_offset = int(f["t_offset"][()])
        t = f["events/t"][:].astype(np.int64)
        ms = f["ms_to_idx"][:].astype(np.int64)
        assert f.attrs["format"] == "eventsim-events/1" and f.attrs["width"] == 64 and f.attrs["seed"] == 7
    np.testing.assert_array_equal(t + t_offset, ev["t"])
    assert ms[0] == 0 and len(ms) == t[-1] // 1000 + 1
    for k in range(len(ms)):
        if ms[k] < len(t):
            assert t[ms[k]] >= 1000 * k
        if ms[k] > 0:
            assert t[ms[k] - 1] < 1000 * k
    back = read_events(path)
    for k in "xytp":
        np.testing.assert_array_equal(back[k], ev[k])
    assert back["t"].dtype == np.int64


def test_each_dataset_has_the_blosc_shuffle_chosen_for_it(tmp_path):
    """Blosc (DSEC's filter 32001) with zstd level 1 everywhere; the bit shuffle for x, t and p, the byte shuffle for y."""
    path = tmp_path / "events.h5"
    write_events(path, sample(5000), width=64, height=48, attrs={})
    bit, byte = hdf5plugin.Blosc.BITSHUFFLE, hdf5plugin.Blosc.SHUFFLE
    shuffles = {"x": bit, "y": byte, "t": bit, "p": bit, "ms_to_idx": byte}
    with h5py.File(path, "r") as f:
        for name, shuffle in shuffles.items():
            plist = f[name if name == "ms_to_idx" else f"events/{name}"].id.get_create_plist()
            assert plist.get_nfilters() == 1, name
            filter_id, _, options, _ = plist.get_filter(0)
            assert filter_id == 32001 and options[4:7] == (1, shuffle, 5), (name, options)  # clevel, shuffle, zstd


def test_the_bytes_do_not_depend_on_which_libzstd_the_process_loaded(tmp_path):
    """The same events give the same file in this process (GL loaded: Mesa brings the system libzstd, which takes the
    place of hdf5plugin's own), in a fresh process without GL, and in one that loads the system libzstd first."""
    import ctypes.util
    import os
    import subprocess
    import sys

    write = ("import sys, numpy as np; from eventsim.formats.events_h5 import write_events; "
             "ev = dict(np.load(sys.argv[1])); write_events(sys.argv[2], ev, width=64, height=48, attrs={})")
    ev = sample(40_000, seed=9)
    np.savez(tmp_path / "ev.npz", **ev)
    write_events(tmp_path / "here.h5", ev, width=64, height=48, attrs={})
    envs = {"fresh.h5": {}}
    system = ctypes.util.find_library("zstd")
    if system:
        envs["system.h5"] = {"LD_PRELOAD": system}
    for name, extra in envs.items():
        subprocess.run([sys.executable, "-c", write, str(tmp_path / "ev.npz"), str(tmp_path / name)], check=True,
                       env={**os.environ, **extra})
        assert (tmp_path / name).read_bytes() == (tmp_path / "here.h5").read_bytes(), name


def test_files_written_with_the_earlier_codec_read_the_same(tmp_path, monkeypatch):
    """Files made before the per-dataset shuffles (Blosc zstd 1, byte shuffle everywhere) read as before: HDF5 records the filters."""
    from eventsim.formats import events_h5

    ev = sample(20_000, seed=3)
    now, before = tmp_path / "now.h5", tmp_path / "before.h5"
    write_events(now, ev, width=64, height=48, attrs={}, t_offset_us=900_000)
    earlier = hdf5plugin.Blosc(cname="zstd", clevel=1, shuffle=hdf5plugin.Blosc.SHUFFLE)
    monkeypatch.setattr(events_h5, "_COMPRESSION", {name: earlier for name in events_h5._COMPRESSION})
    write_events(before, ev, width=64, height=48, attrs={}, t_offset_us=900_000)
    monkeypatch.undo()
    with h5py.File(before, "r") as f:
        assert f["events/x"].id.get_create_plist().get_filter(0)[2][4:7] == (1, hdf5plugin.Blosc.SHUFFLE, 5)
    assert now.read_bytes() != before.read_bytes()
    for path in (now, before):
        with EventsReader(path) as r:
            for window in ((None, None), (1_200_000, 1_300_000)):
                got = r.slice(*window)
                lo, hi = window[0] or 0, window[1] or 1 << 62
                mask = (ev["t"] >= lo) & (ev["t"] < hi)
                for k in "xytp":
                    np.testing.assert_array_equal(got[k], ev[k][mask], err_msg=f"{path.name} {k}")


def test_appends_across_chunk_boundaries_and_late_attributes(tmp_path, monkeypatch):
    """Events are staged a chunk at a time: appends smaller and larger than a chunk, and ending
    mid-chunk, round-trip exactly; attributes given to close() are there."""
    from eventsim.formats import events_h5

    monkeypatch.setattr(events_h5, "_CHUNK_EVENTS", 1000)
    ev = sample(n=12_345)
    path = tmp_path / "events.h5"
    with EventsWriter(path, width=64, height=48, t_offset_us=900_000, attrs={"seed": 7}) as w:
        for a, b in ((0, 1), (1, 999), (999, 1000), (1000, 4500), (4500, 4500), (4500, 12_345)):
            w.append(*(ev[k][a:b].astype(np.int64) for k in "xytp"))  # any integer dtype: converted on the way in
        w.close(attrs={"source_sha256": "abc"})
    with h5py.File(path, "r") as f:
        assert f["events/t"].chunks == (1000,) and f.attrs["source_sha256"] == "abc" and f.attrs["seed"] == 7
    back = read_events(path)
    for k in "xytp":
        np.testing.assert_array_equal(back[k], ev[k])
    with EventsReader(path) as r:
        part = r.slice(1_500_000, 1_600_000)
        mask = (ev["t"] >= 1_500_000) & (ev["t"] < 1_600_000)
        np.testing.assert_array_equal(part["t"], ev["t"][mask])


def test_the_schema_is_what_the_writer_writes(tmp_path):
    """EVENTS_SCHEMA is what the reader and ``eventsim validate`` check: exactly the written datasets and dtypes."""
    path = tmp_path / "e.h5"
    write_events(path, sample(1000), width=64, height=48, attrs={})
    written = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: written.update({name: obj.dtype}) if isinstance(obj, h5py.Dataset) else None)
    assert written == {name: np.dtype(dtype) for name, dtype in EVENTS_SCHEMA.items()}
    assert list(EVENTS_SCHEMA)[: len(EVENT_FIELDS)] == [f"events/{name}" for name in EVENT_FIELDS]


def test_a_bytes_format_tag_reads_as_text(tmp_path):
    path = tmp_path / "e.h5"
    write_events(path, sample(1000), width=64, height=48, attrs={})
    with h5py.File(path, "r+") as f:
        f.attrs["format"] = np.bytes_(EVENTS_FORMAT.encode())
    with h5py.File(path, "r") as f:
        assert isinstance(f.attrs["format"], bytes) and format_tag(f) == EVENTS_FORMAT
    assert len(read_events(path)["t"]) == 1000


def test_slices_equal_a_mask_over_all_events(tmp_path):
    ev = sample(20_000, seed=1, t0=0, span=300_000)
    path = tmp_path / "e.h5"
    write_events(path, ev, width=64, height=48, attrs={})
    rng = np.random.default_rng(2)
    with EventsReader(path) as r:
        assert len(r) == 20_000 and r.width == 64 and r.height == 48
        assert r.t_range_us == (int(ev["t"][0]), int(ev["t"][-1]) + 1)
        windows = [(None, None), (-5, 10), (0, 1000), (299_999, 400_000), (ev["t"][120], ev["t"][120] + 1)]
        windows += [tuple(sorted(rng.integers(-1000, 310_000, 2))) for _ in range(30)]
        for a, b in windows:
            got = r.slice(a, b)
            m = np.ones(len(ev["t"]), bool)
            if a is not None:
                m &= ev["t"] >= a
            if b is not None:
                m &= ev["t"] < b
            np.testing.assert_array_equal(got["t"], ev["t"][m])
            np.testing.assert_array_equal(got["x"], ev["x"][m])


def test_t_end_extends_ms_to_idx_and_empty_file(tmp_path):
    path = tmp_path / "e.h5"
    with EventsWriter(path, width=4, height=4, t_offset_us=0, attrs={}, t_end_us=10_500) as w:
        w.append(np.array([1], np.uint16), np.array([2], np.uint16), np.array([1500]), np.array([1], np.uint8))
    with h5py.File(path, "r") as f:
        np.testing.assert_array_equal(f["ms_to_idx"][:], [0, 0] + [1] * 9)
    empty = tmp_path / "empty.h5"
    write_events(empty, {k: np.zeros(0, np.int64) for k in "xytp"}, width=4, height=4, attrs={})
    assert len(read_events(empty)["t"]) == 0


def test_exception_inside_writer_leaves_nothing(tmp_path):
    path = tmp_path / "e.h5"
    with pytest.raises(RuntimeError):
        with EventsWriter(path, width=4, height=4, t_offset_us=0, attrs={}) as w:
            w.append(np.array([1], np.uint16), np.array([1], np.uint16), np.array([5]), np.array([1], np.uint8))
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_append_checks(tmp_path):
    with EventsWriter(tmp_path / "e.h5", width=4, height=4, t_offset_us=100, attrs={}) as w:
        one = (np.array([1], np.uint16), np.array([1], np.uint16))
        w.append(*one, np.array([500]), np.array([1], np.uint8))
        with pytest.raises(ValueError, match="time order"):
            w.append(*one, np.array([499]), np.array([1], np.uint8))
        with pytest.raises(ValueError, match="t_offset"):
            w.append(*one, np.array([100 + 2**32]), np.array([1], np.uint8))
        with pytest.raises(ValueError, match="sensor"):
            w.append(np.array([4], np.uint16), one[1], np.array([600]), np.array([1], np.uint8))
    with pytest.raises(TypeError, match="attribute"):
        EventsWriter(tmp_path / "f.h5", width=4, height=4, t_offset_us=0, attrs={"config": {"a": 1}})
    assert not (tmp_path / "f.h5").exists() and not partial_path(tmp_path / "f.h5").exists()


def test_foreign_and_truncated_files_name_the_file(tmp_path):
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["events/x"] = np.zeros(3, np.uint16)
    with pytest.raises(FormatError, match="foreign.h5.*format"):
        EventsReader(foreign)
    text = tmp_path / "text.h5"
    text.write_text("not hdf5")
    with pytest.raises(FormatError, match="text.h5.*HDF5"):
        read_events(text)
    good = tmp_path / "good.h5"
    write_events(good, sample(300_000, t0=0), width=64, height=48, attrs={})
    cut = tmp_path / "cut.h5"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(FormatError, match="cut.h5"):
        read_events(cut)
    with pytest.raises(FormatError, match="no such"):
        read_events(tmp_path / "missing.h5")


def dsec_get_events(h5f, t_start_us, t_end_us):
    """DSEC's EventSlicer.get_events (uzh-rpg/DSEC scripts/utils/eventslicer.py), condensed."""
    ms_to_idx = np.asarray(h5f["ms_to_idx"], dtype="int64")
    t_offset = int(h5f["t_offset"][()]) if "t_offset" in h5f else 0
    t0, t1 = t_start_us - t_offset, t_end_us - t_offset
    ms0, ms1 = int(np.floor(t0 / 1000)), int(np.ceil(t1 / 1000))
    if ms1 >= ms_to_idx.size:
        return None  # DSEC: "cannot guarantee window size"
    i0, i1 = ms_to_idx[ms0], ms_to_idx[ms1]
    t = np.asarray(h5f["events/t"][i0:i1])
    a, b = np.searchsorted(t, t0, side="left"), np.searchsorted(t, t1, side="left")
    return {"t": t[a:b] + t_offset, **{k: np.asarray(h5f[f"events/{k}"][i0 + a : i0 + b]) for k in "xyp"}}


def test_dsec_event_slicer_reads_our_files(tmp_path):
    ev = sample(30_000, seed=4, t0=50_000, span=400_000)
    path = tmp_path / "e.h5"
    with EventsWriter(path, width=64, height=48, t_offset_us=40_000, attrs={}, t_end_us=460_000) as w:
        w.append(*(ev[k] for k in "xytp"))
    with h5py.File(path, "r") as f:
        for a, b in [(40_000, 41_000), (123_456, 200_001), (300_000, 460_000)]:
            got = dsec_get_events(f, a, b)
            m = (ev["t"] >= a) & (ev["t"] < b)
            np.testing.assert_array_equal(got["t"], ev["t"][m])
            np.testing.assert_array_equal(got["x"], ev["x"][m])
            np.testing.assert_array_equal(got["p"], ev["p"][m])
