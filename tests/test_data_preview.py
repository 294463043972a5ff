"""Previews: event colours, strip layout with boxes, video files, the command line."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from snn_cl.cli.preview import main
from snn_cl.data.preview import (
    BACKGROUND,
    BOTH_COLOUR,
    BOX_COLOUR,
    OFF_COLOUR,
    ON_COLOUR,
    ORACLE_BOX_COLOUR,
    event_frame,
    render_strip,
    render_video,
    strip_image,
)
from snn_cl.data.sequence import Sequence, save_sequence
from snn_cl.events.types import SensorSize, make_events

SENSOR = SensorSize(40, 30)


def _sequence():
    # frames at 0, 50, 100 ms; RGB frames at twice the sensor size; one box per frame
    events = make_events(
        [10_000, 20_000, 30_000, 40_000, 45_000, 60_000, 90_000],
        [3, 3, 5, 7, 7, 20, 21],
        [2, 2, 1, 4, 4, 20, 21],
        [1, 1, 0, 1, 0, 1, 0],
    )
    frames = np.zeros((3, 60, 80, 3), np.uint8)
    frames[:, :, :, 1] = 100
    boxes = [np.array([[10.0, 10.0, 20.0, 25.0]]), np.zeros((0, 4)), np.array([[0.0, 0.0, 40.0, 30.0]])]
    return Sequence(events, SENSOR, frames, np.array([0, 50_000, 100_000]), boxes, name="tiny")


def test_event_frame_colours_on_off_and_ties():
    ev = _sequence().events_between(0, 50_000)
    image = event_frame(ev, SENSOR)
    assert image.shape == (30, 40, 3) and image.dtype == np.uint8
    assert tuple(image[2, 3]) == ON_COLOUR  # two ON events
    assert tuple(image[1, 5]) == OFF_COLOUR
    assert tuple(image[4, 7]) == BOTH_COLOUR  # one ON, one OFF
    assert tuple(image[0, 0]) == BACKGROUND
    assert (np.any(image != BACKGROUND, axis=2)).sum() == 3


def test_strip_layout_window_and_boxes():
    seq = _sequence()
    strip = strip_image(seq, frame_indices=[1, 2], window_us=50_000)
    # two columns: event panel (30) + 3 px rule + RGB panel resized to the sensor width (30), 4 px gap
    assert strip.shape == (30 + 3 + 30, 2 * 40 + 4, 3)
    first = strip[:30, :40]
    assert tuple(first[2, 3]) == ON_COLOUR  # events in [0, 50 ms) precede frame 1
    second = strip[:30, 44:]
    assert tuple(second[20, 20]) == ON_COLOUR and tuple(second[21, 21]) == OFF_COLOUR
    assert tuple(second[2, 3]) != ON_COLOUR  # outside frame 2's window [50, 100 ms)
    assert tuple(second[29, 39]) == BOX_COLOUR  # frame 2's full-sensor box, drawn on the events
    rgb_panel = strip[33:, 44:]
    assert tuple(rgb_panel[15, 0]) == BOX_COLOUR and tuple(rgb_panel[15, 20])[1] == 100


def test_render_strip_writes_the_image_atomically(tmp_path):
    seq = _sequence()
    out = render_strip(seq, tmp_path / "p" / "strip.png", frame_indices=[1, 2])
    assert sorted(p.name for p in out.parent.iterdir()) == ["strip.png"]
    read = cv2.cvtColor(cv2.imread(str(out)), cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(read, strip_image(seq, frame_indices=[1, 2]))
    with pytest.raises(ValueError, match="no RGB frames"):
        render_strip(Sequence(seq.events, SENSOR, None, seq.frame_times), tmp_path / "x.png")


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_render_video(tmp_path, suffix):
    seq = _sequence()
    out = render_video(seq, tmp_path / f"v{suffix}", fps=20.0, progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]
    if suffix == ".mp4":
        capture = cv2.VideoCapture(str(out))
        frames = []
        while True:
            ok, frame = capture.read()
            if not ok:
                break
            frames.append(frame)
        capture.release()
        assert len(frames) == 2  # 100 ms at 20 fps: t = 50 ms and 100 ms
        assert frames[0].shape == (30, 80, 3)  # events | RGB resized to the sensor height
    else:
        from PIL import Image

        with Image.open(out) as gif:
            assert gif.n_frames == 2 and gif.size == (80, 30)
    with pytest.raises(ValueError, match="suffix"):
        render_video(seq, tmp_path / "v.webm")


def test_command_line_on_a_saved_folder_and_on_synthetic(tmp_path, capsys):
    folder = save_sequence(_sequence(), tmp_path / "seq")
    assert main([str(folder), "--out", str(tmp_path / "a.png"), "--columns", "2"]) == 0
    assert cv2.imread(str(tmp_path / "a.png")).shape == (63, 84, 3)
    assert (
        main(
            [
                "synthetic",
                "--duration",
                "0.2",
                "--people",
                "1",
                "--out",
                str(tmp_path / "s.png"),
                "--video",
                str(tmp_path / "s.gif"),
            ]
        )
        == 0
    )
    assert cv2.imread(str(tmp_path / "s.png")).shape[0] == 260 + 3 + 260
    assert (tmp_path / "s.gif").stat().st_size > 0
    assert "synthetic" in capsys.readouterr().out


def test_command_line_reads_a_folder_named_like_a_cache_entry(tmp_path, monkeypatch, capsys):
    from snn_cl.cli import preview as preview_cli

    def no_build(*args, **kwargs):
        raise AssertionError("a saved folder must be read, not a vtest-drone sequence built")

    monkeypatch.setattr(preview_cli, "load_vtest_drone", no_build)
    save_sequence(_sequence(), tmp_path / "vtest-drone-1-0123456789abcdef")  # a cache folder's name
    monkeypatch.chdir(tmp_path)
    assert main(["vtest-drone-1-0123456789abcdef", "--out", "a.png", "--columns", "2"]) == 0
    assert cv2.imread(str(tmp_path / "a.png")).shape == (63, 84, 3)
    assert "tiny" in capsys.readouterr().out


@pytest.mark.parametrize("suffix", [".png", ".gif"])
def test_written_previews_get_the_usual_file_permissions(tmp_path, suffix):
    import os
    import stat

    mask = os.umask(0o022)
    os.umask(mask)
    seq = _sequence()
    if suffix == ".png":
        out = render_strip(seq, tmp_path / "strip.png", frame_indices=[1, 2])
    else:
        out = render_video(seq, tmp_path / "v.gif", progress=False)
    assert stat.S_IMODE(out.stat().st_mode) == 0o666 & ~mask


@pytest.mark.parametrize(
    "source,message",
    [
        ("missing-folder", "no such sequence folder"),
        ("vtest-drone:7", "K = 0, 1 or 2"),
    ],
)
def test_command_line_refuses_a_missing_folder_or_bad_source_with_exit_code_2(
    tmp_path, monkeypatch, capsys, source, message
):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        main([source, "--out", "x.png"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and source in err and message in err and "Traceback" not in err
    assert not (tmp_path / "x.png").exists()


def _with_oracle_boxes(score=0.87):
    seq = _sequence()
    oracle = [np.zeros((0, 5)), np.zeros((0, 5)), np.array([[20.0, 12.0, 36.0, 28.0, score]])]
    return Sequence(seq.events, SENSOR, seq.frames, seq.frame_times, seq.boxes, None, {}, "tiny", oracle)


def test_oracle_boxes_are_drawn_apart_from_the_ground_truth_with_their_score():
    assert len({ORACLE_BOX_COLOUR, BOX_COLOUR, ON_COLOUR, OFF_COLOUR, BOTH_COLOUR, BACKGROUND}) == 6
    seq = _with_oracle_boxes()
    strip = strip_image(seq, frame_indices=[2], window_us=50_000)
    events, rgb = strip[:30], strip[33:]
    for panel in (events, rgb):
        # the oracle box's edges (sensor pixels 20..35 x 12..27, the RGB panel is at the sensor's scale)
        assert tuple(panel[20, 20]) == ORACLE_BOX_COLOUR and tuple(panel[27, 35]) == ORACLE_BOX_COLOUR
        assert tuple(panel[20, 28]) != ORACLE_BOX_COLOUR  # inside: not filled
        assert tuple(panel[29, 39]) == BOX_COLOUR  # the ground-truth box of frame 2 keeps its colour
    # the score is written above the box: yellowish text pixels in rows 2..11, and only there
    text = events[2:12, 20:40].astype(int)
    yellow = (text[..., 0] > 120) & (text[..., 1] > 100) & (text[..., 2] < 60)
    assert yellow.sum() >= 10
    other = strip_image(_with_oracle_boxes(score=0.11), frame_indices=[2], window_us=50_000)
    assert not np.array_equal(other[2:12, 20:40], strip[2:12, 20:40])  # the digits differ
    np.testing.assert_array_equal(other[12:30], strip[12:30])  # the rest of the event panel is the same


def test_command_line_refuses_a_damaged_folder_with_exit_code_2(tmp_path, capsys):
    folder = save_sequence(_sequence(), tmp_path / "seq")
    (folder / "events.npz").unlink()
    with pytest.raises(SystemExit) as exit_info:
        main([str(folder), "--out", str(tmp_path / "x.png")])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "events.npz: missing file" in err and err.count("\n") == 1
