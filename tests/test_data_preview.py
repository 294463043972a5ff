"""Previews: event colours, strip layout with boxes, video files, the command line."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from snn_cl.data.preview import (
    BACKGROUND, BOTH_COLOUR, BOX_COLOUR, OFF_COLOUR, ON_COLOUR, event_frame, main, render_strip, render_video,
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
    assert main(["synthetic", "--duration", "0.2", "--people", "1", "--out", str(tmp_path / "s.png"),
                 "--video", str(tmp_path / "s.gif")]) == 0
    assert cv2.imread(str(tmp_path / "s.png")).shape[0] == 260 + 3 + 260
    assert (tmp_path / "s.gif").stat().st_size > 0
    assert "synthetic" in capsys.readouterr().out


def test_command_line_reads_a_folder_named_like_a_cache_entry(tmp_path, monkeypatch, capsys):
    from snn_cl.data import vtest_drone

    def no_build(*args, **kwargs):
        raise AssertionError("a saved folder must be read, not a vtest-drone sequence built")

    monkeypatch.setattr(vtest_drone, "load_vtest_drone", no_build)
    save_sequence(_sequence(), tmp_path / "vtest-drone-1-0123456789abcdef")  # a cache folder's name
    monkeypatch.chdir(tmp_path)
    assert main(["vtest-drone-1-0123456789abcdef", "--out", "a.png", "--columns", "2"]) == 0
    assert cv2.imread(str(tmp_path / "a.png")).shape == (63, 84, 3)
    assert "tiny" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="K = 0, 1 or 2"):
        main(["vtest-drone:7", "--out", "b.png"])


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
