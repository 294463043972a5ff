"""Optical-flow frame upsampling and the frame-rhythm measure."""

import cv2
import numpy as np
import pytest

from snn_cl.events import make_events
from snn_cl.events.flow import frame_rhythm_profile, frame_rhythm_ratio, upsample_frames


def texture(height=120, width=200, seed=0):
    rng = np.random.default_rng(seed)
    noise = rng.random((height, width)).astype(np.float32)
    smooth = cv2.GaussianBlur(noise, (0, 0), 3.0)
    smooth = (smooth - smooth.min()) / (smooth.max() - smooth.min())
    return (smooth * 220 + 20).astype(np.uint8)


def translating_pair(shift=8, size=(96, 128)):
    big = texture()
    h, w = size
    y0, x0 = 12, 20
    crop = lambda dx: big[y0 : y0 + h, x0 + dx : x0 + dx + w]
    # content moves left by `shift` px: frame at fraction tau is the crop offset by tau*shift
    return crop(0), crop(shift), crop(shift // 2)


def test_dis_middle_frame_beats_linear_cross_fade():
    frame0, frame1, truth = translating_pair()
    times = [0, 100_000]
    dis = list(upsample_frames([frame0, frame1], times, factor=2, method="dis"))
    linear = list(upsample_frames([frame0, frame1], times, factor=2, method="linear"))
    assert [t for _, t in dis] == [0, 50_000, 100_000]
    margin = (slice(8, -8), slice(8, -8))  # borders see content that enters the view
    err = lambda img: np.abs(img.astype(float) - truth.astype(float))[margin].mean()
    err_dis, err_linear = err(dis[1][0]), err(linear[1][0])
    assert err_linear > 5.0  # the cross-fade is visibly wrong here
    assert err_dis < 0.3 * err_linear


def test_dis_handles_sub_pixel_diagonal_motion():
    big = texture()

    def view(dx, dy):  # the texture seen through a window moved by (dx, dy) px
        shift = np.float32([[1, 0, -(20 + dx)], [0, 1, -(12 + dy)]])
        return cv2.warpAffine(big, shift, (128, 96), flags=cv2.INTER_CUBIC)

    frame0, frame1, truth = view(0, 0), view(5, 3), view(2.5, 1.5)
    err = {}
    for method in ("dis", "linear"):
        middle = list(upsample_frames([frame0, frame1], [0, 1000], factor=2, method=method))[1][0]
        err[method] = np.abs(middle.astype(float) - truth.astype(float))[8:-8, 8:-8].mean()
    assert err["linear"] > 4.0
    assert err["dis"] < 0.25 * err["linear"]


def test_timestamps_evenly_spaced_and_endpoints_are_the_source_frames():
    frame0, frame1, _ = translating_pair()
    frame2 = np.roll(frame1, 3, axis=1)
    times = [1_000, 101_000, 201_000]
    out = list(upsample_frames([frame0, frame1, frame2], times, target_fps=200.0))
    stamps = np.array([t for _, t in out])
    assert len(out) == 41
    np.testing.assert_array_equal(np.diff(stamps), np.full(40, 5_000))
    np.testing.assert_array_equal(out[0][0], frame0)
    np.testing.assert_array_equal(out[20][0], frame1)
    np.testing.assert_array_equal(out[40][0], frame2)
    assert out[20][1] == 101_000 and all(img.dtype == np.uint8 for img, _ in out)


def test_colour_frames_are_warped_per_channel():
    frame0, frame1, truth = translating_pair()
    bgr = lambda g: np.stack([g, 255 - g, g // 2], axis=2)
    middle = list(upsample_frames([bgr(frame0), bgr(frame1)], [0, 10], factor=2))[1][0]
    assert middle.shape == (*frame0.shape, 3)
    err = np.abs(middle.astype(float) - bgr(truth).astype(float))[8:-8, 8:-8].mean()
    assert err < 3.0


def test_upsampling_refuses_bad_arguments():
    frame = np.zeros((10, 12), np.uint8)
    with pytest.raises(ValueError, match="exactly one of factor"):
        list(upsample_frames([frame, frame], [0, 1]))
    with pytest.raises(ValueError, match="increase strictly"):
        list(upsample_frames([frame, frame], [5, 5], factor=2))
    with pytest.raises(ValueError, match="same shape"):
        list(upsample_frames([frame, np.zeros((10, 13), np.uint8)], [0, 1], factor=2))
    with pytest.raises(ValueError, match="more frames than frame times"):
        list(upsample_frames([frame, frame, frame], [0, 1], factor=2))


def test_frame_rhythm_ratio_measures_peaks_at_frame_times():
    frame_times = np.arange(11) * 100_000  # 10 Hz source over 1 s
    rng = np.random.default_rng(0)
    flat = np.sort(rng.integers(0, 1_000_000, 20_000))
    ev_flat = make_events(flat, np.zeros_like(flat), np.zeros_like(flat), np.ones_like(flat))
    assert abs(frame_rhythm_ratio(ev_flat, frame_times, 5000) - 1.0) < 0.05
    # add 5000 events within 5 ms before each frame time: those steps get 2x+ the mean
    burst = (frame_times[1:, None] - rng.integers(1, 5000, (10, 500))).ravel()
    t = np.sort(np.concatenate([flat, burst]))
    ev = make_events(t, np.zeros_like(t), np.zeros_like(t), np.ones_like(t))
    counts, distance = frame_rhythm_profile(ev, frame_times, 5000)
    assert counts.sum() == 25_000 and len(counts) == 200
    # steps next to frame times: the step after t=0, 9 pairs around frames 1..9, the step before t=1 s
    near = distance <= 2500
    assert near.sum() == 20
    expected = counts[near].mean() / counts.mean()
    assert abs(frame_rhythm_ratio(ev, frame_times, 5000) - expected) < 1e-12
    # 10 burst steps of ~600 events and 10 plain of ~100 over a mean of 125: 350 / 125 = 2.8
    assert 2.6 < expected < 3.0


def test_float_colour_frames_in_0_1_are_accepted_like_uint8():
    frame0, frame1, truth = translating_pair()
    bgr = lambda g: np.stack([g, 255 - g, g // 2], axis=2)
    as_uint8 = list(upsample_frames([bgr(frame0), bgr(frame1)], [0, 10], factor=2))[1][0]
    for dtype in (np.float64, np.float32):
        floats = [(bgr(f) / 255.0).astype(dtype) for f in (frame0, frame1)]
        middle = list(upsample_frames(floats, [0, 10], factor=2))[1][0]
        assert middle.dtype == dtype and middle.shape == as_uint8.shape
        # same flow (grey levels quantised alike), so the same frame up to uint8 rounding
        assert np.abs(middle * 255.0 - as_uint8).max() <= 1.0
