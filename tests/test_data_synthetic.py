"""Synthetic scenes: exact boxes, articulated gait, events from people vs. ego-motion, seeding."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from snn_cl.data import synthetic
from snn_cl.data.synthetic import SyntheticParams, SyntheticScene, load_synthetic_sequence, make_synthetic_sequence

STATIC = SyntheticParams(pan_speed_px_s=0.0, zoom_range=(1.2, 1.2), rgb_fps=100.0)


@pytest.mark.parametrize("n_people,seed", [(1, 0), (3, 5)])
def test_boxes_hold_exactly_the_drawn_person_pixels(n_people, seed):
    scene = SyntheticScene(3.0, n_people=n_people, seed=seed)
    seen = 0
    for t in np.linspace(0.0, 3.0, 7):
        with_people, boxes, masks = scene.render(t, return_masks=True)
        background, none, _ = scene.render(t, draw_people=False)
        assert len(none) == 0 and len(boxes) == len(masks)
        changed = np.any(with_people != background, axis=2)
        inside_any = np.zeros_like(changed)
        for box, mask in zip(boxes, masks):
            x1, y1, x2, y2 = box.astype(int)
            inside_any[y1:y2, x1:x2] = True
            # the box is the bounding box of the person's drawn pixels
            ys, xs = np.nonzero(mask)
            np.testing.assert_array_equal(box, [xs.min(), ys.min(), xs.max() + 1, ys.max() + 1])
            if n_people == 1:  # and it is tight around the pixels that changed
                cy, cx = np.nonzero(changed)
                assert cx.min() - x1 <= 2 and x2 - (cx.max() + 1) <= 2
                assert cy.min() - y1 <= 2 and y2 - (cy.max() + 1) <= 2
        # every pixel the people changed lies inside a box
        assert not np.any(changed & ~inside_any)
        seen += len(boxes)
    assert seen >= 5 * n_people  # people stay mostly in view


def test_sequence_layout_any_length():
    params = SyntheticParams(sensor_width=173, sensor_height=130)
    seq = make_synthetic_sequence(0.5, n_people=2, seed=1, params=params)
    assert seq.sensor_size.width == 173 and seq.sensor_size.height == 130
    np.testing.assert_array_equal(seq.frame_times, np.arange(11) * 50_000)
    assert seq.frames.shape == (11, 130, 173, 3)
    assert len(seq.boxes) == 11 and all(b.shape[1] == 4 and len(b) <= 2 for b in seq.boxes)
    assert seq.events.size > 1000 and seq.events["t"].max() <= 500_000
    np.testing.assert_allclose(seq.frame_to_sensor[0], [[1, 0, 0], [0, 1, 0]])
    assert seq.metadata["n_people"] == 2 and len(seq.metadata["walkers"]) == 2


def test_static_camera_events_come_only_from_the_people():
    seq = make_synthetic_sequence(1.0, n_people=2, seed=2, params=STATIC)
    ev = seq.events
    assert ev.size > 1000
    # nearest RGB frame (every 10 ms) for each event; boxes grown by 3 px for motion within 5 ms
    k = np.clip(np.round(ev["t"] / 10_000).astype(int), 0, seq.n_frames - 1)
    inside = np.zeros(ev.size, bool)
    for j in np.unique(k):
        sel = np.flatnonzero(k == j)
        for x1, y1, x2, y2 in seq.boxes[j]:
            inside[sel] |= (
                (ev["x"][sel] >= x1 - 3) & (ev["x"][sel] < x2 + 3) & (ev["y"][sel] >= y1 - 3) & (ev["y"][sel] < y2 + 3)
            )
    assert inside.mean() > 0.999


def test_ego_motion_makes_background_events():
    seq = make_synthetic_sequence(1.0, n_people=1, seed=2, params=SyntheticParams(rgb_fps=100.0))
    ev = seq.events
    k = np.clip(np.round(ev["t"] / 10_000).astype(int), 0, seq.n_frames - 1)
    inside = np.zeros(ev.size, bool)
    for j in np.unique(k):
        sel = np.flatnonzero(k == j)
        for x1, y1, x2, y2 in seq.boxes[j]:
            inside[sel] |= (ev["x"][sel] >= x1) & (ev["x"][sel] < x2) & (ev["y"][sel] >= y1) & (ev["y"][sel] < y2)
    assert 0.3 < (~inside).mean() < 0.98  # background events from the moving camera, people still visible


def test_limbs_swing_at_the_gait_frequency():
    # zoom 1 shows the whole room, so the walker is never clipped by the view's border
    scene = SyntheticScene(4.0, n_people=1, seed=3, params=STATIC.replace(zoom_range=(1.0, 1.0)))
    walker = scene.walkers[0]
    t = np.arange(0.0, 4.0, 0.005)
    widths, heights = [], []
    for ti in t:
        _, boxes, _ = scene.render(ti)
        if len(boxes) == 0:
            widths.append(np.nan)
            heights.append(np.nan)
            continue
        widths.append(boxes[0][2] - boxes[0][0])
        heights.append(boxes[0][3] - boxes[0][1])
    widths = np.asarray(widths)
    heights = np.asarray(heights)
    assert np.isfinite(widths).all()
    w = np.nan_to_num(widths - np.nanmean(widths))
    # the stride opens and closes twice per gait cycle: the box width oscillates at 2 x cadence
    spectrum = np.abs(np.fft.rfft(w * np.hanning(w.size)))
    freqs = np.fft.rfftfreq(w.size, 0.005)
    peak = freqs[1:][np.argmax(spectrum[1:])]
    assert peak == pytest.approx(2 * walker.cadence_hz, rel=0.15)
    assert np.nanstd(widths) / np.nanmean(widths) > 0.1  # articulated, not a rigid sprite
    assert np.nanstd(heights) / np.nanmean(heights) < np.nanstd(widths) / np.nanmean(widths)


def test_seeded_and_deterministic():
    params = SyntheticParams(sensor_width=120, sensor_height=90)
    a = make_synthetic_sequence(0.3, n_people=1, seed=4, params=params)
    b = make_synthetic_sequence(0.3, n_people=1, seed=4, params=params)
    c = make_synthetic_sequence(0.3, n_people=1, seed=5, params=params)
    a.metadata.pop("build_time_s")
    b.metadata.pop("build_time_s")
    assert a == b
    assert not np.array_equal(a.frames, c.frames)


def test_a_cached_scene_reads_back_what_was_rendered(tmp_path, monkeypatch):
    small = SyntheticParams(sensor_width=120, sensor_height=90)
    first = load_synthetic_sequence(0.3, n_people=1, seed=4, params=small, cache_dir=tmp_path)
    fresh = make_synthetic_sequence(0.3, n_people=1, seed=4, params=small)
    for key in ("events", "frames", "frame_times"):
        np.testing.assert_array_equal(getattr(first, key), getattr(fresh, key))
    assert all(np.array_equal(a, b) for a, b in zip(first.boxes, fresh.boxes, strict=True))
    (folder,) = tmp_path.iterdir()
    assert folder.name.startswith("synthetic-s4-p1-d0.3-")

    def no_render(*args, **kwargs):
        raise AssertionError("rendered again")

    monkeypatch.setattr(synthetic, "make_synthetic_sequence", no_render)
    again = load_synthetic_sequence(0.3, n_people=1, seed=4, params=small, cache_dir=tmp_path)
    assert again == first and again.content_digest() == first.content_digest()
    # another scene, other parameters, or an edited renderer is a miss: it renders
    for call in (
        lambda: load_synthetic_sequence(0.3, n_people=1, seed=5, params=small, cache_dir=tmp_path),
        lambda: load_synthetic_sequence(0.3, n_people=1, seed=4, cache_dir=tmp_path),
        lambda: load_synthetic_sequence(0.3, n_people=1, seed=4, params=small, cache_dir=tmp_path, rebuild=True),
    ):
        with pytest.raises(AssertionError, match="rendered again"):
            call()
    monkeypatch.setattr(synthetic, "_renderer_digest", lambda: "0" * 64)
    with pytest.raises(AssertionError, match="rendered again"):
        load_synthetic_sequence(0.3, n_people=1, seed=4, params=small, cache_dir=tmp_path)


def test_parameters_are_validated():
    with pytest.raises(ValueError, match="whole number"):
        SyntheticParams(render_fps=500.0, rgb_fps=30.0)
    with pytest.raises(ValueError, match="world_scale"):
        SyntheticParams(world_scale=0.5)
    with pytest.raises(ValueError, match="emulator must be an EmulatorParams"):
        SyntheticParams(emulator={"c_pos": 0.2})
    with pytest.raises(ValueError, match="n_people"):
        SyntheticScene(1.0, n_people=-1)


@pytest.mark.parametrize("width,height", [(8, 8), (32, 24), (64, 48)])
def test_small_sensors_get_a_room_too(width, height):
    # the furniture is drawn in absolute pixels: a canvas under 140 px used to fail ("high <= 0")
    params = SyntheticParams(sensor_width=width, sensor_height=height, pan_speed_px_s=0.0)
    for seed in range(4):
        seq = make_synthetic_sequence(0.1, n_people=1, seed=seed, params=params)
        assert seq.frames.shape == (3, height, width, 3)  # RGB at 20 fps: 0, 50, 100 ms
        assert seq.frames[0].std() > 5.0  # a textured room, not a flat fill
        for frame, boxes in zip(seq.frames, seq.boxes):
            assert np.all(boxes[:, [0, 2]] <= width) and np.all(boxes[:, [1, 3]] <= height)


def test_room_canvas_above_the_minimum_is_drawn_directly():
    from snn_cl.data.synthetic import make_room_canvas

    canvas, floor_y = make_room_canvas(140, 100, seed=3)
    small, small_floor = make_room_canvas(70, 50, seed=3)  # drawn at 140 x 100 and halved
    np.testing.assert_allclose(small.astype(float), cv2.resize(canvas, (70, 50), interpolation=cv2.INTER_AREA), atol=0)
    assert small_floor == round(floor_y / 2)
