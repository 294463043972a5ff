"""Binning and downsampling: hand-computed references, exact streaming == whole-stream on real data."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from snn_cl.events import SensorSize, empty_events, make_events, time_index
from snn_cl.events.binning import (
    StreamingBinner,
    bin_event_counts,
    bin_events,
    downsample_events,
    iter_spike_steps,
)

DAVIS346 = SensorSize(346, 260)


@pytest.fixture(scope="module")
def street_events():
    """The real DAVIS346 recording, time-sorted (78,830 events, 346 x 260)."""
    from snn_cl.assets import asset_path
    from snn_cl.events import read_events

    events = read_events(asset_path("davis346_street.aedat4"))
    assert events.shape[0] == 78_830
    return events


def _stream(events, chunk_borders, **kwargs):
    binner = StreamingBinner(DAVIS346, **kwargs)
    pieces = [binner.push(events[a:b]) for a, b in zip(chunk_borders[:-1], chunk_borders[1:])]
    pieces.append(binner.flush())
    return torch.cat(pieces), binner


# --------------------------------------------------------------------------- hand-computed references
def test_bins_match_hand_computed_reference():
    sensor = SensorSize(4, 3)
    # t, x, y, p with dt = 10: steps are [100,110), [110,120), [120,130)
    events = make_events(
        t=[100, 105, 109, 110, 110, 125, 129],
        x=[0, 0, 3, 1, 1, 2, 3],
        y=[0, 0, 2, 1, 1, 0, 2],
        p=[1, 1, 0, 0, 1, 1, 0],
    )
    spikes = bin_events(events, sensor, dt_us=10)
    expected = torch.zeros(3, 2, 3, 4, dtype=torch.bool)
    expected[0, 1, 0, 0] = True  # two ON events at (0,0) merge into one spike
    expected[0, 0, 2, 3] = True  # t=109 is still step 0
    expected[1, 0, 1, 1] = True  # t=110 is on the border: belongs to step 1
    expected[1, 1, 1, 1] = True
    expected[2, 1, 0, 2] = True
    expected[2, 0, 2, 3] = True
    assert spikes.dtype == torch.bool
    assert spikes.shape == (3, 2, 3, 4)
    assert torch.equal(spikes, expected)

    counts = bin_event_counts(events, sensor, dt_us=10)
    assert counts.dtype == torch.int32
    assert counts[0, 1, 0, 0] == 2
    assert int(counts.sum()) == 7
    assert torch.equal(counts > 0, expected)


def test_window_defaults_and_explicit_window():
    sensor = SensorSize(2, 2)
    events = make_events(t=[1000, 1004, 1020], x=[0, 1, 1], y=[0, 0, 1], p=[1, 0, 1])
    # default t_start = first event, n_steps reaches the last event: (1020-1000)//5 + 1 = 5
    spikes = bin_events(events, sensor, dt_us=5)
    assert spikes.shape[0] == 5
    assert spikes[0].sum() == 2 and spikes[4, 1, 1, 1] and spikes[1:4].sum() == 0
    # unsorted input gives the same (t_start = earliest t)
    assert torch.equal(bin_events(events[::-1].copy(), sensor, dt_us=5), spikes)
    # explicit window [1003, 1013): only t=1004 is inside, in step 0; the others are left out
    windowed = bin_event_counts(events, sensor, dt_us=5, t_start=1003, n_steps=2)
    assert windowed.shape == (2, 2, 2, 2)
    assert int(windowed.sum()) == 1 and windowed[0, 0, 0, 1] == 1
    # a window longer than the data gives trailing empty steps
    long = bin_events(events, sensor, dt_us=5, n_steps=8)
    assert long.shape[0] == 8 and torch.equal(long[:5], spikes) and long[5:].sum() == 0


def test_empty_input():
    sensor = SensorSize(5, 4)
    assert bin_events(empty_events(), sensor).shape == (0, 2, 4, 5)
    assert bin_event_counts(empty_events(), sensor, t_start=0, n_steps=3).sum() == 0
    assert bin_event_counts(empty_events(), sensor, t_start=0, n_steps=3).shape == (3, 2, 4, 5)
    out, size = downsample_events(empty_events(), sensor, 2)
    assert out.shape == (0,) and size == SensorSize(2, 2)
    binner = StreamingBinner(sensor)
    assert binner.push(empty_events()).shape == (0, 2, 4, 5)
    assert binner.flush().shape == (0, 2, 4, 5)


def test_counts_sum_to_events_inside_window(street_events):
    # dt = 50 ms keeps the int32 count tensors small (48 steps, 35 MB for the whole file)
    t0 = int(street_events["t"][0])
    t_start, n_steps, dt = t0 + 123_457, 20, 50_000
    counts = bin_event_counts(street_events, DAVIS346, dt, t_start=t_start, n_steps=n_steps)
    t = street_events["t"]
    in_window = (t >= t_start) & (t < t_start + n_steps * dt)
    assert 0 < int(in_window.sum()) < street_events.shape[0]
    assert int(counts.sum()) == int(in_window.sum())
    assert int(counts[:, 1].sum()) == int((in_window & (street_events["p"] == 1)).sum())  # ON channel
    whole = bin_event_counts(street_events, DAVIS346, dt)
    assert whole.shape[0] == (int(t[-1]) - t0) // dt + 1
    assert int(whole.sum()) == street_events.shape[0]
    assert torch.equal(whole > 0, bin_events(street_events, DAVIS346, dt))


# --------------------------------------------------------------------------- downsampling
def test_downsample_maps_coordinates_and_floors_size():
    sensor = SensorSize(7, 5)  # odd sizes: floor(7/2) x floor(5/2) = 3 x 2
    events = make_events(t=[1, 2, 3, 4, 5], x=[0, 1, 5, 6, 3], y=[0, 1, 3, 0, 4], p=[1, 0, 1, 1, 0])
    out, size = downsample_events(events, sensor, 2)
    assert size == SensorSize(3, 2)
    # x=6 -> 3 (outside width 3) and y=4 -> 2 (outside height 2) are dropped
    assert out["t"].tolist() == [1, 2, 3]
    assert out["x"].tolist() == [0, 0, 2]
    assert out["y"].tolist() == [0, 0, 1]
    assert out["p"].tolist() == [1, 0, 1]
    assert out.dtype == events.dtype
    assert events["x"].tolist() == [0, 1, 5, 6, 3]  # input untouched


def test_downsample_davis346_to_paper_input_size(street_events):
    out, size = downsample_events(street_events, DAVIS346, 2)
    assert size == SensorSize(173, 130) and size.shape == (130, 173)
    assert out.shape[0] == street_events.shape[0]  # even sizes: nothing dropped
    np.testing.assert_array_equal(out["x"], street_events["x"] // 2)
    np.testing.assert_array_equal(out["y"], street_events["y"] // 2)
    np.testing.assert_array_equal(out["t"], street_events["t"])
    # a downsampled spike is the OR of its 2x2 block of input spikes
    full = bin_events(street_events, DAVIS346)
    pooled = full.view(full.shape[0], 2, 130, 2, 173, 2).any(dim=5).any(dim=3)
    assert torch.equal(bin_events(out, size), pooled)


# --------------------------------------------------------------------------- streaming == whole stream
@pytest.mark.parametrize("chunk", [1, 7, 1000, 50_000])
def test_streaming_equals_whole_stream_on_real_file(street_events, chunk):
    whole = bin_events(street_events, DAVIS346)
    n = street_events.shape[0]
    borders = list(range(0, n, chunk)) + [n]
    streamed, binner = _stream(street_events, borders)
    assert streamed.shape == whole.shape == (472, 2, 260, 346)
    assert torch.equal(streamed, whole)
    assert binner.pending_events == 0


def test_streaming_chunks_split_exactly_at_bin_borders(street_events):
    t = street_events["t"]
    dt = 5000
    whole = bin_events(street_events, DAVIS346, dt)
    # cut where a step begins: the first event of every 3rd step starts a new chunk
    steps = (t - t[0]) // dt
    starts = np.flatnonzero(np.diff(steps)) + 1
    borders = [0, *starts[::3].tolist(), street_events.shape[0]]
    streamed, _ = _stream(street_events, borders)
    assert torch.equal(streamed, whole)
    # a chunk whose last event sits exactly on a border leaves that step open, not emitted
    binner = StreamingBinner(DAVIS346, dt)
    first = binner.push(street_events[: starts[0] + 1])
    assert first.shape[0] == 1 and binner.next_step == 1 and binner.pending_events == 1


def test_streaming_with_downsample_and_explicit_start(street_events):
    t0 = int(street_events["t"][0])
    t_start = t0 + 2_345  # not on an event: events before it must be left out in both paths
    down, size = downsample_events(street_events, DAVIS346, 2)
    n = street_events.shape[0]
    whole = bin_events(down, size, t_start=t_start, n_steps=(int(down["t"][-1]) - t_start) // 5000 + 1)
    streamed, binner = _stream(street_events, list(range(0, n, 777)) + [n], t_start=t_start, downsample=2)
    assert binner.sensor_size == SensorSize(173, 130)
    assert torch.equal(streamed, whole)


def test_iter_spike_steps_yields_each_step(street_events):
    chunks = (street_events[i : i + 5000] for i in range(0, street_events.shape[0], 5000))
    steps = list(iter_spike_steps(chunks, DAVIS346, downsample=2))
    down, size = downsample_events(street_events, DAVIS346, 2)
    assert all(s.shape == (2, 130, 173) for s in steps)
    assert torch.equal(torch.stack(steps), bin_events(down, size))


@pytest.mark.parametrize("chunking", [{"chunk_us": 5000}, {"chunk_us": 12_345}, {"chunk_events": 3000}])
def test_iter_spike_steps_on_file_stream(street_events, chunking):
    # the file read chunk by chunk (chunk_us = dt puts every chunk border on a bin border)
    from snn_cl.assets import asset_path
    from snn_cl.events import iter_events

    chunks = iter_events(asset_path("davis346_street.aedat4"), **chunking)
    steps = torch.stack(list(iter_spike_steps(chunks, DAVIS346)))
    assert torch.equal(steps, bin_events(street_events, DAVIS346))


def test_streaming_refuses_going_back_in_time():
    sensor = SensorSize(4, 4)
    binner = StreamingBinner(sensor, dt_us=10)
    binner.push(make_events([0, 5, 12], [0, 1, 2], [0, 0, 0], [1, 1, 1]))
    binner.push(make_events([12, 13], [0, 0], [0, 0], [0, 0]))  # equal time across a border is fine
    with pytest.raises(ValueError, match=r"back in time.*t=11 .*t=13"):
        binner.push(make_events([11], [0], [0], [1]))
    binner.flush()
    with pytest.raises(RuntimeError, match="after flush"):
        binner.push(make_events([20], [0], [0], [1]))
    binner.reset()
    assert binner.push(make_events([0], [0], [0], [1])).shape == (0, 2, 4, 4)


# --------------------------------------------------------------------------- validation at the boundary
def test_bad_input_is_refused_with_clear_message():
    sensor = SensorSize(4, 3)
    good = make_events([0, 1], [0, 3], [0, 2], [0, 1])
    with pytest.raises(ValueError, match=r"x spans \[4, 4\] but the sensor width is 4"):
        bin_events(make_events([0], [4], [0], [1]), sensor)
    with pytest.raises(ValueError, match=r"y spans \[3, 3\] but the sensor height is 3"):
        bin_event_counts(make_events([0], [0], [3], [1]), sensor)
    # -1 / +1 is a polarity convention (OFF = -1, tonic / text datasets): mapped, not refused
    assert bin_events(make_events([0], [0], [0], [-1]), sensor)[0, 0, 0, 0]
    with pytest.raises(ValueError, match=r"polarity p takes the values 2; expected 0 \(OFF\) / 1 \(ON\)"):
        bin_events(make_events([0], [0], [0], [2]), sensor)
    with pytest.raises(ValueError, match="dt_us must be a positive integer"):
        bin_events(good, sensor, dt_us=0)
    with pytest.raises(ValueError, match="n_steps must be a non-negative integer"):
        bin_events(good, sensor, n_steps=-1)
    with pytest.raises(ValueError, match="factor must be a positive integer"):
        downsample_events(good, sensor, 1.5)
    with pytest.raises(TypeError, match="structured numpy array with fields t, x, y, p"):
        bin_events(np.zeros((3, 4)), sensor)
    with pytest.raises(ValueError, match=r"lacks the field\(s\) \['p'\]"):
        bin_events(np.zeros(2, dtype=[("t", "<i8"), ("x", "<u2"), ("y", "<u2")]), sensor)
    with pytest.raises(ValueError, match="chunk: x spans"):
        StreamingBinner(sensor).push(make_events([0], [9], [0], [1]))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_device_scatter_equals_cpu(street_events):
    cpu = bin_event_counts(street_events, DAVIS346)
    gpu = bin_event_counts(street_events, DAVIS346, device="cuda")
    assert gpu.device.type == "cuda" and torch.equal(gpu.cpu(), cpu)
    assert torch.equal(bin_events(street_events, DAVIS346, device="cuda").cpu(), cpu > 0)
    n = street_events.shape[0]
    streamed, _ = _stream(street_events, list(range(0, n, 5000)) + [n], device="cuda")
    assert streamed.device.type == "cuda" and torch.equal(streamed.cpu(), cpu > 0)


@pytest.mark.parametrize("side", ["left", "right"])
def test_time_index_agrees_with_numpy_searchsorted(side):
    rng = np.random.default_rng(4)
    t = np.sort(rng.integers(0, 500, 2_000))  # many repeated timestamps
    events = make_events(t, rng.integers(0, 40, t.size), rng.integers(0, 30, t.size), rng.integers(0, 2, t.size))
    queries = np.array([[-5, 0, 1, 250], [499, 500, 10_000, int(t[7])]])
    expected = np.searchsorted(t, queries, side)
    got = time_index(events, queries, side)
    assert got.dtype == np.int64 and got.shape == queries.shape
    np.testing.assert_array_equal(got, expected)
    assert time_index(events, int(t[100]), side) == int(np.searchsorted(t, t[100], side))
    assert time_index(events, t[100] + 0.5, side) == int(np.searchsorted(t, t[100] + 0.5, side))
    assert time_index(empty_events(), [3, 9], side).tolist() == [0, 0]


def test_time_index_refuses_an_unknown_side():
    with pytest.raises(ValueError, match="side must be 'left' or 'right'"):
        time_index(empty_events(3), 0, side="middle")
