"""`eventsim view`: an mp4 that decodes back and a contact sheet."""

import math
import os

import cv2
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from click.testing import CliRunner

from eventsim.cli import main
from eventsim.tools.dataset import resolve_sequence
from test_tools_common import H, W, read_only, run_cli, write_sequence


def test_view_writes_a_playable_video_and_a_sheet(tmp_path):
    root = tmp_path / "DATA"
    write_sequence(root, 1, 0)
    out = tmp_path / "prev"
    result = CliRunner().invoke(main, ["view", str(root / "town01/seq_0000"), "--out", str(out), "--sheet-rows", "3"])
    assert result.exit_code == 0, result.output
    cap = cv2.VideoCapture(str(out.with_suffix(".mp4")))
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    cap.release()
    scale = -(-192 // H)
    assert len(frames) == 5  # one per label frame
    assert frames[0].shape == (H * scale + 24, 4 * W * scale, 3)
    assert frames[2].std() > 10  # not blank
    sheet = cv2.imread(str(out.with_suffix(".png")))
    assert sheet.shape == (24 + 3 * (H * scale + 24), 4 * W * scale, 3)


def test_view_refuses_a_non_sequence(tmp_path):
    result = CliRunner().invoke(main, ["view", str(tmp_path)])
    assert result.exit_code == 2 and "not a sequence folder" in result.output


@pytest.mark.parametrize("option, value, words", [
    ("--fps", "0", "--fps must be between 0.01 and 1000 frames per second, got 0.0"),
    ("--fps", "nan", "--fps must be between 0.01 and 1000 frames per second, got nan"),
    ("--fps", "inf", "got inf"),
    ("--fps", "-25", "got -25.0"),
    ("--fps", "1e9", "got 1000000000.0"),
    ("--window-ms", "nan", "--window-ms must be a finite number > 0, got nan"),
    ("--window-ms", "inf", "--window-ms must be a finite number > 0, got inf"),
    ("--window-ms", "0", "--window-ms must be a finite number > 0, got 0.0"),
    ("--window-ms", "1e-9", "--window-ms must be at least 0.001 (one microsecond)"),
    ("--scale", "100", "100 is not in the range 1<=x<=16"),
])
def test_view_refuses_an_option_out_of_range_and_writes_nothing(tmp_path, option, value, words):
    root = tmp_path / "DATA"
    write_sequence(root, 1, 0)
    code, out = run_cli("view", root / "town01/seq_0000", "--out", tmp_path / "prev", option, value)
    assert code == 2 and words in out, out
    assert sorted(os.listdir(tmp_path)) == ["DATA"]


def test_view_leaves_no_half_written_video(tmp_path, monkeypatch):
    import eventsim.tools.view as view

    root = tmp_path / "DATA"
    write_sequence(root, 1, 0)
    real, calls = view.preview_frame, []

    def fails_on_the_third(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise OSError(5, "Input/output error")
        return real(*args, **kwargs)

    monkeypatch.setattr(view, "preview_frame", fails_on_the_third)
    with pytest.raises(OSError):
        view.make_preview(resolve_sequence(root / "town01/seq_0000"), tmp_path / "out" / "prev")
    assert os.listdir(tmp_path / "out") == []


@pytest.mark.parametrize("sub, words", [("prev", "OpenCV cannot write an mp4 (mp4v) there"), ("new/prev", "cannot create the folder")])
def test_view_into_a_read_only_folder(tmp_path, sub, words):
    root = tmp_path / "DATA"
    write_sequence(root, 1, 0)
    ro = tmp_path / "ro"
    ro.mkdir()
    with read_only(ro):
        code, out = run_cli("view", root / "town01/seq_0000", "--out", ro / sub)
        assert code == 2 and words in out and "choose" in out, out
        assert os.listdir(ro) == []


@settings(max_examples=200, deadline=None)
@given(fps=st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from([0.0, 0.01, 1000.0, 1e308, -0.0]),
       window_ms=st.none() | st.floats(allow_nan=True, allow_infinity=True))
def test_view_options_are_checked_before_anything_is_read(tmp_path_factory, fps, window_ms):
    """Any float: a ConfigError naming the option when out of range, else on to the sequence (here missing)."""
    from eventsim.errors import ConfigError, FormatError
    from eventsim.tools.dataset import SequenceRef
    from eventsim.tools.view import make_preview

    ref = SequenceRef(tmp_path_factory.getbasetemp() / "nowhere", "town01/seq_0000", 1, 0, "train")
    window_ok = window_ms is None or (math.isfinite(window_ms) and window_ms > 0)
    fps_ok = 0.01 <= fps <= 1000
    expected, option = (FormatError, None) if window_ok and fps_ok else (ConfigError, "--window-ms" if not window_ok else "--fps")
    with pytest.raises(expected) as info:
        make_preview(ref, tmp_path_factory.getbasetemp() / "prev", fps=fps, window_ms=window_ms)
    assert type(info.value) is expected and (option is None or str(info.value).startswith(f"{option} must be"))
