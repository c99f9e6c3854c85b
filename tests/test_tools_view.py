"""`eventsim view`: an mp4 that decodes back and a contact sheet."""

import cv2
from click.testing import CliRunner

from eventsim.cli import main
from test_tools_common import H, W, write_sequence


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
