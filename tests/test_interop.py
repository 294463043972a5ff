"""Events as other libraries give them: tonic's arrays, sensor sizes, transforms and readers, and
dv-processing's EventStore, taken as they come; count frames as spikes; the torch datasets.

Checked against tonic and dv-processing themselves (both in the dev extra)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from snn_cl.events import (
    EVENT_DTYPE,
    SensorSize,
    bin_event_counts,
    bin_events,
    downsample_events,
    make_events,
    read_recording,
    spikes_from_counts,
    validate_events,
    write_events,
)

tonic = pytest.importorskip("tonic")
dv = pytest.importorskip("dv_processing")

SENSOR = SensorSize(34, 30)


def _ours(n=4000, seed=0, span_us=100_000):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, span_us, n))
    return make_events(t, rng.integers(0, SENSOR.width, n), rng.integers(0, SENSOR.height, n), rng.integers(0, 2, n))


def _tonic(events):
    # tonic's own layout: (x int16, y int16, t int64, p bool), its field order
    return tonic.io.make_structured_array(events["x"], events["y"], events["t"], events["p"].astype(bool))


def test_tonic_arrays_and_sensor_sizes_bin_as_ours():
    events = _ours()
    theirs = _tonic(events)
    assert theirs.dtype == tonic.io.events_struct and SENSOR.tonic == (34, 30, 2)
    expected = bin_events(events, SENSOR, 5000)
    assert torch.equal(bin_events(theirs, SENSOR.tonic, 5000), expected)
    down, size = downsample_events(theirs, (34, 30, 2), 2)
    ours_down, ours_size = downsample_events(events, SENSOR, 2)
    assert size == ours_size and torch.equal(bin_events(down, size, 5000), bin_events(ours_down, ours_size, 5000))
    # tonic's own Downsample by 1/2 maps pixels as we do
    halved = tonic.transforms.Downsample(spatial_factor=0.5)(theirs.copy())
    assert np.array_equal(halved["x"], ours_down["x"]) and np.array_equal(halved["y"], ours_down["y"])
    with pytest.raises(TypeError, match=r"tonic's \(width, height, 2\)"):
        bin_events(events, (34, 30, 3), 5000)


def test_to_spike_tensor_equals_tonic_to_frame_counts_above_zero():
    from snn_cl.data import ToSpikeTensor

    theirs = _tonic(_ours())
    frames = tonic.transforms.ToFrame(sensor_size=SENSOR.tonic, time_window=5000)(theirs)
    spikes = ToSpikeTensor(SENSOR.tonic, dt_us=5000)(theirs)
    assert spikes.dtype == torch.bool and spikes.shape[1:] == (2, SENSOR.height, SENSOR.width)
    # tonic drops the last, partial window; every window it keeps is ours
    assert frames.shape[0] in (spikes.shape[0], spikes.shape[0] - 1)
    assert torch.equal(spikes_from_counts(frames), spikes[: frames.shape[0]])
    # a transform in tonic's style: it composes with tonic's own
    composed = tonic.transforms.Compose([tonic.transforms.Denoise(filter_time=10_000), ToSpikeTensor(SENSOR.tonic)])
    denoised = tonic.transforms.Denoise(filter_time=10_000)(theirs)
    assert torch.equal(composed(theirs), bin_events(denoised, SENSOR, 5000))
    assert ToSpikeTensor(SENSOR.tonic, downsample=2)(theirs).shape[2:] == (15, 17)


def test_tonic_read_aedat4_array_with_its_on_field(davis346_path):
    theirs = tonic.io.read_aedat4(str(davis346_path))
    assert "on" in theirs.dtype.names and "p" not in theirs.dtype.names
    recording = read_recording(davis346_path)
    assert np.array_equal(validate_events(theirs, recording.sensor_size), recording.events)
    head = theirs[:200_000]
    assert torch.equal(
        bin_events(head, recording.sensor_size, 5000), bin_events(recording.events[:200_000], recording.sensor_size)
    )


def test_dv_processing_event_store_and_its_numpy_layout():
    events = _ours(300)
    store = dv.EventStore()
    for e in events:
        store.push_back(int(e["t"]), int(e["x"]), int(e["y"]), bool(e["p"]))
    array = store.numpy()
    assert array.dtype.names == ("timestamp", "x", "y", "polarity")
    expected = bin_events(events, SENSOR, 5000)
    assert torch.equal(bin_events(store, SENSOR, 5000), expected)
    assert torch.equal(bin_events(array, SENSOR, 5000), expected)
    assert np.array_equal(validate_events(store, SENSOR), events)
    assert np.array_equal(validate_events(array, SENSOR), events)


@pytest.mark.parametrize("convention", ["bool", "minus_one", "int_0_1"])
def test_every_polarity_convention_bins_alike(convention):
    events = _ours(500)
    other = np.zeros(events.size, dtype=[("t", "<i8"), ("x", "<i2"), ("y", "<i2"), ("p", "i1")])
    other["t"], other["x"], other["y"] = events["t"], events["x"], events["y"]
    if convention == "bool":
        other = other.astype([("t", "<i8"), ("x", "<i2"), ("y", "<i2"), ("p", "?")])
        other["p"] = events["p"].astype(bool)
    elif convention == "minus_one":
        other["p"] = np.where(events["p"] > 0, 1, -1)
    else:
        other["p"] = events["p"]
    assert torch.equal(bin_events(other, SENSOR), bin_events(events, SENSOR))
    assert np.array_equal(validate_events(other, SENSOR), events)


def test_bad_polarities_and_missing_fields_are_refused_with_one_line():
    events = _ours(10)
    bad = events.copy()
    bad["p"][3] = 2
    with pytest.raises(
        ValueError, match=r"polarity p takes the values 0, 1, 2; expected 0 \(OFF\) / 1 \(ON\), -1 / \+1"
    ):
        bin_events(bad, SENSOR)
    unnamed = np.zeros(3, dtype=[("time", "<i8"), ("x", "<u2"), ("y", "<u2"), ("p", "i1")])
    with pytest.raises(ValueError, match=r"lacks the field\(s\) \['t'\] \(looked for t: t or timestamp or ts\)"):
        bin_events(unnamed, SENSOR)


def test_count_frames_become_the_spikes_of_the_same_bins():
    events = _ours()
    counts = bin_event_counts(events, SENSOR, 5000)
    assert counts.max() > 1
    assert torch.equal(spikes_from_counts(counts), bin_events(events, SENSOR, 5000))
    assert torch.equal(spikes_from_counts(counts.numpy().astype(np.float32)), bin_events(events, SENSOR, 5000))
    with pytest.raises(ValueError, match="negative values"):
        spikes_from_counts(-counts)
    with pytest.raises(ValueError, match="not whole numbers"):
        spikes_from_counts(counts.float() / 3)


def test_an_event_file_dataset_feeds_a_data_loader(tmp_path):
    from torch.utils.data import DataLoader

    from snn_cl.data import EventFileDataset, ToSpikeTensor

    paths = []
    for seed in range(3):
        events = _ours(800, seed)
        paths.append(write_events(tmp_path / f"r{seed}.npz", events, SENSOR))
    dataset = EventFileDataset(paths, transform=ToSpikeTensor(SENSOR, 5000, downsample=2))
    assert len(dataset) == 3
    items = list(DataLoader(dataset, batch_size=None))
    for seed, spikes in enumerate(items):
        down, size = downsample_events(_ours(800, seed), SENSOR, 2)
        assert torch.equal(spikes, bin_events(down, size, 5000))
    raw = EventFileDataset(paths)
    assert raw[0].dtype == EVENT_DTYPE and raw.recording(1).sensor_size == SENSOR
    with pytest.raises(FileNotFoundError, match="no such file .*missing.npz"):
        EventFileDataset([tmp_path / "missing.npz"])


def test_a_sequence_dataset_gives_spikes_label_steps_and_boxes_for_the_detector():
    from snn_cl.data import SequenceDataset, make_synthetic_sequence
    from snn_cl.learn import ContinualDetector

    sequence = make_synthetic_sequence(0.3, 1, seed=0, progress=False)
    dataset = SequenceDataset([sequence], dt_us=5000, downsample=8, label_source="ground_truth")
    item = dataset[0]
    size = dataset.input_size()
    assert item.spikes.shape[1:] == (2, size.height, size.width) and item.spikes.dtype == torch.bool
    assert len(item.label_steps) == len(item.boxes) > 0
    assert np.all(np.diff(item.label_steps) >= 0) and item.label_steps[-1] < item.spikes.shape[0]
    j = len(item.boxes) // 2
    frame = int(item.frames[j])
    assert np.allclose(item.boxes[j] * 8, sequence.boxes[frame])
    assert item.label_steps[j] == (sequence.frame_times[frame] - sequence.events["t"][0]) // 5000
    detector = ContinualDetector(
        height=size.height, width=size.width, kernel_size=10, stride=5, n_kernels=4, readout_kernel=3
    )
    labels = dict(zip(item.label_steps.tolist(), item.boxes))
    for k, spikes in enumerate(item.spikes):
        label = detector.label_from_boxes(labels[k]) if k in labels else None
        attention = detector.step(spikes, label)
    assert attention.shape == detector.grid
