"""DVS emulator: crossing counts and interpolated times, refractory, noise, determinism, streaming."""

import numpy as np
import pytest

from snn_cl.events import EVENT_DTYPE
from snn_cl.events.emulator import DVSEmulator, EmulatorParams, emulate_frames

EXACT = dict(c_sigma=0.0, log_eps=1e-9)  # identical pixels, log(I) exactly


def ramp_frames(log_start, log_end, n_frames, t_end_us, shape=(1, 1)):
    """Frames whose log intensity ramps linearly in time from log_start to log_end."""
    times = np.linspace(0, t_end_us, n_frames).round().astype(np.int64)
    levels = log_start + (log_end - log_start) * times / t_end_us
    frames = [np.full(shape, np.exp(level)) for level in levels]
    return frames, times


@pytest.mark.parametrize("n_frames", [2, 7])
def test_ramp_up_emits_k_on_events_at_analytic_crossing_times(n_frames):
    c = 0.2
    k = 5
    # ramp by 5.5 C over 1 s: crossings j*C happen at t_j = j*C / slope
    log_start, rise, t_end = np.log(0.05), 5.5 * c, 1_000_000
    frames, times = ramp_frames(log_start, log_start + rise, n_frames, t_end)
    events = emulate_frames(frames, times, EmulatorParams(c_pos=c, c_neg=c, **EXACT), progress=False)
    assert events.dtype == EVENT_DTYPE
    assert len(events) == k
    assert np.all(events["p"] == 1)
    analytic = np.arange(1, k + 1) * c / rise * t_end
    np.testing.assert_allclose(events["t"], analytic, atol=1.0)
    assert np.all(np.diff(events["t"]) > 0)


def test_ramp_down_emits_off_events():
    c_neg = 0.3
    log_start, fall, t_end = np.log(0.9), 3.5 * c_neg, 200_000
    frames, times = ramp_frames(log_start, log_start - fall, 4, t_end)
    events = emulate_frames(frames, times, EmulatorParams(c_pos=0.1, c_neg=c_neg, **EXACT), progress=False)
    assert len(events) == 3
    assert np.all(events["p"] == 0)
    np.testing.assert_allclose(events["t"], np.arange(1, 4) * c_neg / fall * t_end, atol=1.0)


def test_events_lie_inside_their_frame_interval_and_reference_moves_by_k_c():
    # one frame step of 2.5 C: two events inside (0, 1000], then a step back of 2.5 C gives
    # two OFF events (reference at 2 C, signal back to 0: crossings at 1 C and 0 C)
    c = 0.25
    emulator = DVSEmulator(1, 1, EmulatorParams(c_pos=c, c_neg=c, **EXACT))
    base = 0.1
    assert len(emulator.feed(np.full((1, 1), base), 0)) == 0
    up = emulator.feed(np.full((1, 1), base * np.exp(2.5 * c)), 1000)
    np.testing.assert_allclose(up["t"], [400, 800], atol=1.0)
    assert np.all(up["p"] == 1)
    down = emulator.feed(np.full((1, 1), base), 2000)
    # from 2.5C down to 0: crossings of 1C and 0C at fractions 0.6 and 1.0 of the interval
    np.testing.assert_allclose(down["t"], [1600, 2000], atol=1.0)
    assert np.all(down["p"] == 0)


@pytest.mark.parametrize("time_offset", [0, 0.37])  # integer and fractional frame times
def test_refractory_period_respected_and_thins_fast_ramps(time_offset):
    rng = np.random.default_rng(3)
    refractory = 500
    shape = (16, 16)
    # random walk of log intensity fast enough to cross many times per frame
    n = 40
    logs = np.cumsum(rng.normal(0, 0.6, size=(n, *shape)), axis=0) - 3
    frames = np.exp(np.clip(logs, -8, 0))
    times = np.arange(n) * 2000 + time_offset
    params = EmulatorParams(c_pos=0.15, c_neg=0.15, refractory_us=refractory, seed=1, **EXACT)
    with_refr = emulate_frames(frames, times, params, progress=False)
    without = emulate_frames(frames, times, params.replace(refractory_us=0), progress=False)
    assert len(with_refr) < 0.8 * len(without)  # the period bites in this scene
    order = np.lexsort((with_refr["t"], with_refr["y"].astype(np.int64) * 100 + with_refr["x"]))
    ev = with_refr[order]
    same_pixel = (np.diff(ev["x"].astype(int)) == 0) & (np.diff(ev["y"].astype(int)) == 0)
    gaps = np.diff(ev["t"])[same_pixel]
    assert gaps.size > 100
    assert gaps.min() >= refractory


def test_refractory_with_noise_is_the_greedy_selection_over_signal_and_noise():
    rng = np.random.default_rng(8)
    shape = (8, 8)
    n = 30
    logs = np.cumsum(rng.normal(0, 0.5, size=(n, *shape)), axis=0) - 3
    frames = np.exp(np.clip(logs, -8, 0))
    times = np.arange(n) * 2000
    refractory = 400
    # enough noise that most pixels see noise events close to their signal events
    params = EmulatorParams(c_pos=0.2, c_neg=0.2, noise_rate_hz=300.0, refractory_us=refractory, seed=5, **EXACT)
    kept = emulate_frames(frames, times, params, progress=False)
    candidates = emulate_frames(frames, times, params.replace(refractory_us=0), progress=False)
    as_set = lambda ev: {(int(e["x"]), int(e["y"]), int(e["t"]), int(e["p"])) for e in ev}
    kept_set, all_set = as_set(kept), as_set(candidates)
    assert kept_set <= all_set and len(kept) == len(kept_set)
    n_noise_like = 0
    for x in range(shape[1]):
        for y in range(shape[0]):
            mine = np.sort(kept["t"][(kept["x"] == x) & (kept["y"] == y)])
            assert np.all(np.diff(mine) >= refractory)
            others = np.sort(candidates["t"][(candidates["x"] == x) & (candidates["y"] == y)])
            dropped = np.setdiff1d(others, mine)
            # greedy: each dropped candidate has a kept event at most R before it (+1 µs rounding)
            before = np.searchsorted(mine, dropped, side="right") - 1
            assert np.all(before >= 0)  # a pixel's first event is always kept
            assert np.all(dropped - mine[before] <= refractory)
            n_noise_like += dropped.size
    assert n_noise_like > 100  # the selection had work to do


def test_static_scene_without_noise_emits_nothing():
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, size=(30, 40), dtype=np.uint8)
    events = emulate_frames([frame] * 20, np.arange(20) * 5000, EmulatorParams(seed=2), progress=False)
    assert len(events) == 0


def test_noise_rate_matches_setting():
    rate = 5.0  # Hz per pixel
    shape = (50, 60)
    n_frames, dt = 21, 100_000  # 2 s
    frame = np.full(shape, 0.5)
    params = EmulatorParams(noise_rate_hz=rate, noise_on_fraction=0.3, seed=7)
    events = emulate_frames([frame] * n_frames, np.arange(n_frames) * dt, params, progress=False)
    seconds = (n_frames - 1) * dt * 1e-6
    expected = rate * shape[0] * shape[1] * seconds  # 30 000
    assert abs(len(events) - expected) < 0.1 * expected
    assert abs(events["p"].mean() - 0.3) < 0.02
    assert events["t"].min() > 0 and events["t"].max() <= (n_frames - 1) * dt
    # timestamps uniform: each tenth of the span holds about a tenth of the events
    counts, _ = np.histogram(events["t"], bins=10, range=(0, seconds * 1e6))
    assert np.all(np.abs(counts / len(events) - 0.1) < 0.02)
    assert np.all(np.diff(events["t"]) >= 0)


def moving_scene(n=12, shape=(24, 32), seed=0):
    rng = np.random.default_rng(seed)
    texture = rng.integers(20, 236, size=(shape[0], shape[1] + n * 2), dtype=np.uint8)
    frames = np.stack([texture[:, 2 * i : 2 * i + shape[1]] for i in range(n)])
    return frames, np.arange(n, dtype=np.int64) * 10_000


def test_same_seed_same_events_different_seed_different_events():
    frames, times = moving_scene()
    params = EmulatorParams(noise_rate_hz=2.0, refractory_us=100, seed=11)
    a = emulate_frames(frames, times, params, progress=False)
    b = emulate_frames(frames, times, params, progress=False)
    c = emulate_frames(frames, times, params.replace(seed=12), progress=False)
    assert len(a) > 1000
    np.testing.assert_array_equal(a, b)
    assert len(a) != len(c) or not np.array_equal(a, c)


def test_threshold_mismatch_has_the_set_std():
    params = EmulatorParams(c_pos=0.3, c_neg=0.25, c_sigma=0.04, seed=5)
    emulator = DVSEmulator(200, 300, params)
    assert abs(emulator.c_pos_map.std() - 0.04) < 0.002
    assert abs(emulator.c_neg_map.std() - 0.04) < 0.002
    assert abs(emulator.c_pos_map.mean() - 0.3) < 0.002
    assert abs(emulator.c_neg_map.mean() - 0.25) < 0.002
    # no mismatch: every pixel at the nominal threshold
    flat = DVSEmulator(10, 10, params.replace(c_sigma=0.0))
    assert np.all(flat.c_pos_map == 0.3)


def test_streaming_frame_by_frame_equals_one_shot():
    frames, times = moving_scene(n=10)
    params = EmulatorParams(noise_rate_hz=1.0, refractory_us=200, cutoff_hz=80.0, seed=4)
    one_shot = emulate_frames(frames, times, params, progress=False)
    emulator = DVSEmulator(frames.shape[1], frames.shape[2], params)
    chunks = [emulator.feed(frame, t) for frame, t in zip(frames, times)]
    # each chunk lies in its own frame interval and is sorted
    for i, chunk in enumerate(chunks[1:], start=1):
        assert np.all((chunk["t"] > times[i - 1]) & (chunk["t"] <= times[i]))
        assert np.all(np.diff(chunk["t"]) >= 0)
    np.testing.assert_array_equal(np.concatenate(chunks), one_shot)


def test_bgr_frames_are_converted_to_grey():
    frames, times = moving_scene(n=5)
    bgr = np.repeat(frames[..., None], 3, axis=3)
    params = EmulatorParams(seed=1)
    np.testing.assert_array_equal(
        emulate_frames(bgr, times, params, progress=False), emulate_frames(frames, times, params, progress=False)
    )


def test_rgb_channel_order_weights_red_and_blue_accordingly():
    frames, times = moving_scene(n=5)
    colour = np.stack([frames, frames // 2, frames // 4], axis=3)  # channel 0 bright, 2 dark
    params = EmulatorParams(seed=1)
    as_rgb = emulate_frames(colour, times, params, progress=False, channel_order="rgb")
    as_bgr = emulate_frames(colour, times, params, progress=False, channel_order="bgr")
    reference_rgb = emulate_frames(colour[..., ::-1], times, params, progress=False)
    np.testing.assert_array_equal(as_rgb, reference_rgb)
    assert not np.array_equal(as_rgb, as_bgr)
    with pytest.raises(ValueError, match="channel_order must be"):
        DVSEmulator(4, 4, channel_order="grb")


def test_uint8_and_float_frames_give_the_same_events():
    frames, times = moving_scene(n=6)
    params = EmulatorParams(seed=3, refractory_us=50)
    as_uint8 = emulate_frames(frames, times, params, progress=False)
    as_float = emulate_frames(frames / 255.0, times, params, progress=False)
    assert len(as_uint8) > 500
    np.testing.assert_array_equal(as_uint8, as_float)


def test_low_pass_delays_and_leak_adds_on_events():
    c = 0.2
    step = np.exp(np.log(0.1) + 4.5 * c)
    frames = [np.full((1, 1), 0.1)] + [np.full((1, 1), step)] * 10
    times = np.arange(11) * 1000
    sharp = emulate_frames(frames, times, EmulatorParams(c_pos=c, c_neg=c, **EXACT), progress=False)
    slow = emulate_frames(frames, times, EmulatorParams(c_pos=c, c_neg=c, cutoff_hz=100.0, **EXACT), progress=False)
    assert len(sharp) == 4 and np.all(sharp["t"] <= 1000)
    # tau = 1.6 ms: by 10 ms the filter settles to within 0.2 % of the step, all 4 events emerge late
    assert len(slow) == 4 and slow["t"][-1] > 3000
    leak = EmulatorParams(c_pos=c, c_neg=c, leak_rate_hz=10.0, **EXACT)
    static = emulate_frames([np.full((3, 3), 0.5)] * 11, np.arange(11) * 100_000, leak, progress=False)
    # 1 s at 10 Hz: each pixel crosses ten times (the tenth exactly at the end, may round away)
    assert np.all(static["p"] == 1)
    assert 9 * 9 <= len(static) <= 10 * 9


def test_bad_input_is_refused_with_a_clear_message():
    with pytest.raises(ValueError, match="c_pos must be a positive"):
        EmulatorParams(c_pos=0.0)
    with pytest.raises(ValueError, match="refractory_us"):
        EmulatorParams(refractory_us=-1)
    emulator = DVSEmulator(4, 5)
    emulator.feed(np.zeros((4, 5), np.uint8), 100)
    with pytest.raises(ValueError, match=r"does not match the emulator's sensor"):
        emulator.feed(np.zeros((5, 4), np.uint8), 200)
    with pytest.raises(ValueError, match="must increase strictly"):
        emulator.feed(np.zeros((4, 5), np.uint8), 100)
    with pytest.raises(ValueError, match=r"intensities in \[0, 1\], got values in \[200, 200\]"):
        emulator.feed(np.full((4, 5), 200.0), 300)
    with pytest.raises(ValueError, match="frames but"):
        emulate_frames(np.zeros((3, 4, 5), np.uint8), [0, 1], progress=False)


# --- calibration against the real DAVIS346 recording -----------------------------------------


@pytest.fixture(scope="module")
def davis_recording(davis346_path):
    """davis346_street.aedat4: 59 APS frames and the real events of the same scene."""
    from snn_cl.events import read_recording

    recording = read_recording(davis346_path)
    assert recording.frames.shape == (59, 260, 346)
    return recording


@pytest.fixture(scope="module")
def davis_street(davis_recording):
    """APS frames and times (first 20 frames) and all real events of davis346_street.aedat4."""
    return davis_recording.frames[:20], davis_recording.frame_times[:20], davis_recording.events


def test_compare_to_real_reports_counts_and_correlation(davis_street):
    from snn_cl.events.calibration import compare_to_real

    frames, times, events = davis_street
    report = compare_to_real(frames, times, events, EmulatorParams(c_pos=0.2, c_neg=0.2))
    inside = (events["t"] > times[0]) & (events["t"] <= times[-1])
    assert report["n_real"] == int(inside.sum())
    assert report["count_ratio"] == pytest.approx(report["n_emulated"] / report["n_real"])
    n_on = int((events[inside]["p"] == 1).sum())
    n_emulated_on = report["count_ratio_on"] * n_on
    n_emulated_off = report["count_ratio_off"] * (report["n_real"] - n_on)
    assert n_emulated_on + n_emulated_off == pytest.approx(report["n_emulated"])
    # a naive emulator overshoots the real event count (the prototype: 2.4x) yet correlates clearly
    assert report["count_ratio"] > 1.5
    assert 0.4 < report["correlation"] < 0.95
    # the emulated event rate follows the real one over time (one step per 40 ms APS interval)
    assert report["rate_step_us"] == 40_000 and report["rate_correlation"] > 0.5


def test_calibration_matches_counts_without_losing_correlation(davis_street):
    from snn_cl.events.calibration import calibrate_thresholds

    frames, times, events = davis_street
    start = EmulatorParams(c_pos=0.2, c_neg=0.2)
    fitted, report = calibrate_thresholds(frames, times, events, start, grid={"log_eps": (0.02, 0.1)}, progress=False)
    after, before = report["after"], report["before"]
    assert abs(after["count_ratio"] - 1) < 0.1
    assert abs(after["count_ratio_on"] - 1) < 0.1 and abs(after["count_ratio_off"] - 1) < 0.1
    assert after["correlation"] >= before["correlation"]
    assert after["params"]["c_pos"] == fitted.c_pos and fitted.log_eps in (0.02, 0.1)


def test_davis346_preset_still_matches_the_real_recording(davis_recording):
    from snn_cl.events.calibration import compare_to_real

    recording = davis_recording
    report = compare_to_real(
        recording.frames, recording.frame_times, recording.events, EmulatorParams.davis346(), upsample=4
    )
    assert abs(report["count_ratio_on"] - 1) < 0.05 and abs(report["count_ratio_off"] - 1) < 0.05
    assert report["correlation"] > 0.9
    naive = compare_to_real(recording.frames, recording.frame_times, recording.events, EmulatorParams())
    assert naive["count_ratio"] > 2.0 and naive["correlation"] < report["correlation"] - 0.1


def test_calibration_refuses_bad_input_with_a_clear_message(davis_street):
    from snn_cl.events.calibration import calibrate_thresholds, compare_to_real

    frames, times, events = davis_street
    with pytest.raises(ValueError, match="got 20 frames but 19 frame times"):
        compare_to_real(frames, times[:-1], events)
    with pytest.raises(ValueError, match="fields t, x, y, p"):
        compare_to_real(frames, times, np.zeros((10, 4)))
    with pytest.raises(ValueError, match="exceed the frame size"):
        compare_to_real(frames[:, :100, :100], times, events)
    with pytest.raises(ValueError, match="grid keys must be among"):
        calibrate_thresholds(frames, times, events, grid={"threshold": (0.1,)}, progress=False)


def test_calibration_command_prints_the_fit_and_writes_a_readable_json(davis346_path, tmp_path, capsys):
    import json
    import os
    import stat

    from snn_cl.cli.calibrate import main

    out = tmp_path / "fit.json"
    args = [str(davis346_path), "--frames", "10", "--upsample", "1", "--log-eps", "0.1", "--json", str(out)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert text.startswith("10 APS frames, flow upsampling x1") and "after " in text
    report = json.loads(out.read_text())
    assert abs(report["after"]["count_ratio_on"] - 1) < 0.02 and abs(report["after"]["count_ratio_off"] - 1) < 0.02
    assert report["after"]["correlation"] > report["before"]["correlation"]
    mask = os.umask(0o022)
    os.umask(mask)
    assert stat.S_IMODE(out.stat().st_mode) == 0o666 & ~mask  # not a private temp file
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fit.json"]
    with pytest.raises(SystemExit) as exit_info:
        main([str(tmp_path / "missing.aedat4")])
    assert exit_info.value.code == 2 and "missing.aedat4" in capsys.readouterr().err


def test_signals_landing_exactly_on_threshold_levels_keep_events_in_their_interval():
    # log intensities on exact multiples of C (as uint8 frames without mismatch often give):
    # float round-off used to leave a pixel a hair beyond its threshold, so the next interval
    # put its crossing at the interval's start (an event in the previous chunk) or, for a pixel
    # that did not move, at 0/0 = NaN µs (an int64-min timestamp)
    rng = np.random.default_rng(0)
    n_events = 0
    for trial in range(40):
        c = float(rng.choice([0.1, 0.2, 0.3, 0.15, 0.25]))
        emulator = DVSEmulator(20, 20, EmulatorParams(c_pos=c, c_neg=c, c_sigma=0.0, log_eps=1e-12))
        level = rng.integers(-30, 0, (20, 20)).astype(float)
        t = 0
        emulator.feed(np.exp(level * c), t)
        for _ in range(30):
            level = np.clip(level + rng.choice([0, 1, 2, -1, 0.5], size=level.shape), -40, 0)
            t_next = t + int(rng.integers(1, 50))
            with np.errstate(all="raise"):  # no 0/0 on the way
                events = emulator.feed(np.exp(level * c), t_next)
            assert np.all((events["t"] > t) & (events["t"] <= t_next))
            n_events += events.size
            t = t_next
    assert n_events > 100_000


def test_uint8_frames_without_mismatch_keep_events_in_their_interval():
    frames, times = moving_scene(n=40, shape=(40, 60), seed=2)
    frames = np.concatenate([frames, frames[::-1]])  # back and forth: pixels revisit grey levels
    times = np.arange(len(frames), dtype=np.int64) * 2000
    emulator = DVSEmulator(40, 60, EmulatorParams(c_sigma=0.0))
    emulator.feed(frames[0], int(times[0]))
    for k in range(1, len(frames)):
        events = emulator.feed(frames[k], int(times[k]))
        assert np.all((events["t"] > times[k - 1]) & (events["t"] <= times[k]))


def test_rate_correlation_bins_by_the_real_aps_intervals(davis_recording):
    # one APS interval of the file is 40,001 µs: a fixed 40,000 µs grid added a 1 µs last bin,
    # nearly empty in both series, which inflated the correlation
    from snn_cl.events.calibration import RealComparison

    recording = davis_recording
    edges = recording.frame_times
    assert sorted(set(np.diff(edges).tolist())) == [40_000, 40_001]
    comparison = RealComparison(recording.frames, edges, recording.events)
    params = EmulatorParams.davis346()
    report = comparison.evaluate(params)
    emulated = comparison.emulate(params)  # deterministic: the same events evaluate() scored

    def rate(t):  # events per second in each APS interval (t_k, t_k+1]
        counts = [int(((t > a) & (t <= b)).sum()) for a, b in zip(edges[:-1], edges[1:])]
        return np.array(counts) / (np.diff(edges) * 1e-6)

    expected = np.corrcoef(rate(emulated["t"]), rate(recording.events["t"]))[0, 1]
    assert report["rate_bins"] == len(edges) - 1
    assert report["rate_correlation"] == pytest.approx(expected, abs=1e-12)


def test_fractional_frame_times_are_used_exactly_not_truncated():
    c = 0.2
    base = 0.1
    params = EmulatorParams(c_pos=c, c_neg=c, **EXACT)
    # rise 2.05 C over 10.9 µs crosses at 5.32 and 10.63 µs -> ticks 6 and 11 (ceil); truncating
    # the frame time to 10 µs put the crossings at 4.88 and 9.76 -> 5 and 10
    emulator = DVSEmulator(1, 1, params)
    emulator.feed(np.full((1, 1), base), 0.0)
    events = emulator.feed(np.full((1, 1), base * np.exp(2.05 * c)), 10.9)
    np.testing.assert_array_equal(events["t"], [6, 11])
    assert emulator.t_us == 10.9
    # a fractional start: frames at 0.6 and 10.6 µs, rise 2.2 C: crossings at 5.15 and 9.69 -> 6, 10
    # (truncated to 0 and 10 µs: 4.55 and 9.09 -> 5, 10)
    emulator = DVSEmulator(1, 1, params)
    emulator.feed(np.full((1, 1), base), 0.6)
    events = emulator.feed(np.full((1, 1), base * np.exp(2.2 * c)), 10.6)
    np.testing.assert_array_equal(events["t"], [6, 10])
    with pytest.raises(ValueError, match="finite numbers of µs"):
        emulator.feed(np.full((1, 1), base), float("nan"))


def test_event_times_are_the_ceil_of_the_analytic_crossings_with_float_frame_times():
    rng = np.random.default_rng(4)
    c = 0.25
    params = EmulatorParams(c_pos=c, c_neg=c, **EXACT)
    checked = 0
    for _ in range(200):
        t_start = float(rng.uniform(0.0, 3.0))
        t_end = t_start + float(rng.uniform(30.0, 5000.0))
        rise = float(rng.uniform(1.1, 6.7)) * c
        analytic = t_start + np.arange(1, int(rise / c) + 1) * c / rise * (t_end - t_start)
        if np.any(np.abs(analytic - np.round(analytic)) < 1e-6):
            continue  # a crossing on a tick: float round-off decides, not this test's subject
        frames = [np.full((1, 1), 0.8 * np.exp(-rise)), np.full((1, 1), 0.8)]
        events = emulate_frames(frames, np.array([t_start, t_end]), params, progress=False)
        np.testing.assert_array_equal(events["t"], np.ceil(analytic).astype(np.int64))
        checked += 1
    assert checked > 190
