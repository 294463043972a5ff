"""Sequence: validation, exact save/load round trip, atomic writes, content hash and cache."""

from __future__ import annotations

import json

import numpy as np
import pytest

from snn_cl.data.sequence import (
    CODE_VERSION,
    Sequence,
    SequenceFileError,
    content_hash,
    load_or_build,
    load_sequence,
    save_sequence,
)
from snn_cl.events.types import EVENT_DTYPE, SensorSize, make_events


def _sequence(n_events=500, n_frames=4, frame_size=(40, 30), with_boxes=True, seed=0):
    rng = np.random.default_rng(seed)
    sensor = SensorSize(32, 24)
    t = np.sort(rng.integers(0, 300_000, n_events))
    events = make_events(t, rng.integers(0, 32, n_events), rng.integers(0, 24, n_events), rng.integers(0, 2, n_events))
    frames = rng.integers(0, 256, (n_frames, frame_size[1], frame_size[0], 3), dtype=np.uint8)
    times = np.arange(n_frames, dtype=np.int64) * 100_000
    boxes = None
    if with_boxes:
        boxes = [rng.uniform(0, 10, (k, 4)) + np.array([0, 0, 10, 10]) for k in (2, 0, 1, 3)[:n_frames]]
    meta = {"source": "unit", "params": {"a": (1, 2), "b": 0.1 + 0.2, "nested": {"z": np.int64(3)}}, "seed": 7}
    return Sequence(events, sensor, frames, times, boxes, None, meta, name="unit-seq")


def test_save_load_round_trip_is_exact(tmp_path):
    seq = _sequence()
    path = save_sequence(seq, tmp_path / "seq")
    loaded = load_sequence(path)
    assert loaded == seq
    assert loaded.events.dtype == EVENT_DTYPE
    np.testing.assert_array_equal(loaded.events, seq.events)
    np.testing.assert_array_equal(loaded.frames, seq.frames)
    assert [b.shape for b in loaded.boxes] == [(2, 4), (0, 4), (1, 4), (3, 4)]
    for a, b in zip(loaded.boxes, seq.boxes):
        np.testing.assert_array_equal(a, b)  # bit-exact floats
    assert loaded.metadata["params"]["a"] == [1, 2]  # tuples are normalised to lists on construction
    assert loaded.metadata["params"]["b"] == 0.1 + 0.2
    # only the finished folder is left: the temporary one was renamed
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seq"]


def test_round_trip_without_boxes_and_frames(tmp_path):
    seq = _sequence(with_boxes=False)
    assert load_sequence(save_sequence(seq, tmp_path / "a")) == seq
    bare = Sequence(seq.events, seq.sensor_size, None, seq.frame_times, name="bare")
    loaded = load_sequence(save_sequence(bare, tmp_path / "b"))
    assert loaded == bare and loaded.frames is None
    empty = Sequence(np.zeros(0, EVENT_DTYPE), SensorSize(8, 8), None, np.zeros(0, np.int64))
    assert load_sequence(save_sequence(empty, tmp_path / "c")) == empty


def test_events_file_is_readable_by_the_event_reader(tmp_path):
    from snn_cl.events import read_events

    seq = _sequence()
    path = save_sequence(seq, tmp_path / "seq")
    np.testing.assert_array_equal(read_events(path / "events.npz"), seq.events)


def test_overwrite_replaces_the_folder(tmp_path):
    first, second = _sequence(seed=0), _sequence(seed=1)
    save_sequence(first, tmp_path / "seq")
    save_sequence(second, tmp_path / "seq")
    assert load_sequence(tmp_path / "seq") == second
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seq"]


def test_equality_sees_every_field():
    seq = _sequence()
    other = _sequence()
    assert seq == other
    other.boxes[0][0, 0] += 1e-9
    assert seq != other
    other = _sequence()
    other.frames[0, 0, 0, 0] ^= 1
    assert seq != other


def test_frame_to_sensor_defaults_to_the_size_ratio_and_maps_boxes():
    seq = _sequence(frame_size=(64, 48))  # sensor 32x24: half size
    np.testing.assert_allclose(seq.frame_to_sensor[0], [[0.5, 0, 0], [0, 0.5, 0]])
    box = np.array([[10.0, 4.0, 30.0, 40.0]])
    np.testing.assert_allclose(seq.frame_boxes_to_sensor(box, 1), [[5.0, 2.0, 15.0, 20.0]])
    np.testing.assert_allclose(seq.sensor_boxes_to_frame(seq.frame_boxes_to_sensor(box, 1), 1), box)


def test_bad_input_is_refused_with_a_clear_message():
    seq = _sequence()
    with pytest.raises(ValueError, match="dtype"):
        Sequence(np.zeros(3), seq.sensor_size, None, seq.frame_times)
    bad = seq.events.copy()
    bad["x"][0] = 40
    with pytest.raises(ValueError, match="outside the 32x24 sensor"):
        Sequence(bad, seq.sensor_size, None, seq.frame_times)
    with pytest.raises(ValueError, match="sorted by t"):
        Sequence(seq.events[::-1], seq.sensor_size, None, seq.frame_times)
    with pytest.raises(ValueError, match="3 frames but 4 frame_times"):
        Sequence(seq.events, seq.sensor_size, seq.frames[:3], seq.frame_times)
    with pytest.raises(ValueError, match="RGB uint8"):
        Sequence(seq.events, seq.sensor_size, seq.frames.astype(np.float32), seq.frame_times)
    with pytest.raises(ValueError, match="strictly increasing"):
        Sequence(seq.events, seq.sensor_size, None, np.array([0, 0, 1, 2]))
    with pytest.raises(ValueError, match="one \\[k, 4\\] array per frame"):
        Sequence(seq.events, seq.sensor_size, seq.frames, seq.frame_times, seq.boxes[:2])
    with pytest.raises(ValueError, match="x2 >= x1"):
        Sequence(seq.events, seq.sensor_size, seq.frames, seq.frame_times, [np.array([[5, 0, 1, 1.0]])] * 4)
    with pytest.raises(TypeError, match="cannot store a object"):
        Sequence(seq.events, seq.sensor_size, None, seq.frame_times, metadata={"x": object()})


def test_damaged_folders_are_refused_naming_the_file(tmp_path):
    path = save_sequence(_sequence(), tmp_path / "seq")
    with pytest.raises(SequenceFileError, match="no such sequence folder"):
        load_sequence(tmp_path / "missing")
    (path / "frames" / "000002.png").write_bytes(b"not a png")
    with pytest.raises(SequenceFileError, match="000002.png"):
        load_sequence(path)
    path = save_sequence(_sequence(), tmp_path / "seq2")
    (path / "events.npz").write_bytes(b"truncated")
    with pytest.raises(SequenceFileError, match=r"events\.npz.*unreadable"):
        load_sequence(path)
    path = save_sequence(_sequence(), tmp_path / "seq3")
    header = json.loads((path / "sequence.json").read_text())
    header["n_events"] = 3
    (path / "sequence.json").write_text(json.dumps(header))
    with pytest.raises(SequenceFileError, match="holds 500 events, the header says 3"):
        load_sequence(path)
    (path / "sequence.json").write_text("{")
    with pytest.raises(SequenceFileError, match="sequence.json: invalid JSON"):
        load_sequence(path)


def test_content_hash_is_canonical_and_sensitive():
    a = {"frame_range": [0, 265], "seed": 0, "params": {"zoom": (1.1, 1.8), "pan": 17.0}}
    b = {"params": {"pan": 17.0, "zoom": [1.1, 1.8]}, "seed": 0, "frame_range": (0, 265)}
    assert content_hash(a) == content_hash(b)  # key order and tuple/list do not matter
    assert len(content_hash(a)) == 64
    assert content_hash(a) != content_hash({**a, "seed": 1})
    assert content_hash(a) != content_hash({**a, "params": {"zoom": (1.1, 1.8), "pan": 17.000001}})
    assert content_hash(a) != content_hash(a, code_version=CODE_VERSION + "-next")


def test_load_or_build_reuses_only_identical_builds(tmp_path):
    calls = []

    def build(seed):
        def run():
            calls.append(seed)
            return _sequence(seed=seed)

        return run

    first = load_or_build("unit", {"seed": 0}, build(0), cache_dir=tmp_path)
    again = load_or_build("unit", {"seed": 0}, build(0), cache_dir=tmp_path)
    assert calls == [0]
    assert again == first
    assert again.metadata["build_hash"] == content_hash({"seed": 0})
    assert again.metadata["build_params"] == {"seed": 0}
    load_or_build("unit", {"seed": 1}, build(1), cache_dir=tmp_path)
    assert calls == [0, 1]
    load_or_build("unit", {"seed": 0}, build(0), cache_dir=tmp_path, rebuild=True)
    assert calls == [0, 1, 0]
    # a damaged cache entry is rebuilt, not trusted
    folder = tmp_path / f"unit-{content_hash({'seed': 0})[:16]}"
    (folder / "arrays.npz").unlink()
    rebuilt = load_or_build("unit", {"seed": 0}, build(0), cache_dir=tmp_path)
    assert calls == [0, 1, 0, 0] and rebuilt == first


def test_from_a_real_davis346_recording_round_trips(tmp_path, davis346_path):
    from snn_cl.events import read_recording

    recording = read_recording(davis346_path)
    seq = Sequence.from_recording(recording)
    assert seq.events.size == 78_830 and seq.n_frames == 59
    assert seq.frames.shape == (59, 260, 346, 3)
    np.testing.assert_array_equal(seq.frames[7, :, :, 2], recording.frames[7])  # grey repeated into RGB
    offset = seq.metadata["time_offset_us"]
    assert offset == min(int(recording.events["t"].min()), int(recording.frame_times[0]))
    np.testing.assert_array_equal(seq.frame_times + offset, recording.frame_times)
    np.testing.assert_array_equal(seq.events["t"] + offset, np.sort(recording.events["t"], kind="stable"))
    assert load_sequence(save_sequence(seq, tmp_path / "street")) == seq


def test_public_names_resolve_lazily():
    import snn_cl.data as data

    for name in data.__all__:
        assert getattr(data, name) is not None
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        data.nope


def test_slice_keeps_events_frames_and_boxes_of_the_interval():
    seq = _sequence()
    part = seq.slice(100_000, 250_000)
    np.testing.assert_array_equal(part.frame_times, [100_000, 200_000])
    np.testing.assert_array_equal(part.frames, seq.frames[1:3])
    assert [len(b) for b in part.boxes] == [0, 1]
    t = part.events["t"]
    assert t.min() >= 100_000 and t.max() < 250_000
    assert t.size == int(((seq.events["t"] >= 100_000) & (seq.events["t"] < 250_000)).sum())
    assert part.metadata["slice_us"] == [100_000, 250_000]
    with pytest.raises(ValueError, match="t_end > t_start"):
        seq.slice(5, 5)


def test_saved_folders_get_the_usual_permissions_not_private_temp_ones(tmp_path):
    import os
    import stat

    mask = os.umask(0o022)
    os.umask(mask)
    path = save_sequence(_sequence(), tmp_path / "seq")
    save_sequence(_sequence(seed=1), path)  # the replace path too
    modes = {p.relative_to(tmp_path).as_posix(): stat.S_IMODE(p.stat().st_mode) for p in [path, *path.rglob("*")]}
    for name, mode in modes.items():
        expected = (0o777 if (tmp_path / name).is_dir() else 0o666) & ~mask
        assert mode == expected, f"{name}: {oct(mode)} instead of {oct(expected)}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seq"]


@pytest.mark.parametrize("column,problem", [("p", "polarity outside 0/1"), ("t", "non-integer t")])
def test_load_validates_the_events_as_the_event_reader_does(tmp_path, column, problem):
    path = save_sequence(_sequence(), tmp_path / "seq")
    with np.load(path / "events.npz") as data:
        columns = {key: data[key] for key in data.files}
    if column == "p":
        columns["p"] = columns["p"].copy()
        columns["p"][3] = 5  # was accepted as an int8 polarity 5
    else:
        columns["t"] = columns["t"].astype(np.float64)
        columns["t"][3] += 0.5  # was silently truncated to whole µs
    np.savez(path / "events.npz", **columns)
    with pytest.raises(SequenceFileError, match=rf"events\.npz: 1 events have (a )?{problem}"):
        load_sequence(path)


def _oracle_boxes(seed=0, n_frames=4):
    rng = np.random.default_rng(seed)
    out = []
    for k in (1, 3, 0, 2)[:n_frames]:
        corner = rng.uniform(0, 20, (k, 2))
        out.append(np.column_stack([corner, corner + rng.uniform(1, 10, (k, 2)), rng.uniform(0.3, 1, k)]))
    return out


def _labelled(seed=0, oracle_boxes=True):
    seq = _sequence(seed=seed)
    meta = {**seq.metadata, "oracle": {"identity": {"oracle": "fake", "config": {"t": 0.5}, "weights_sha256": None}}}
    return Sequence(
        seq.events,
        seq.sensor_size,
        seq.frames,
        seq.frame_times,
        seq.boxes,
        None,
        meta,
        seq.name,
        _oracle_boxes(seed) if oracle_boxes else None,
    )


def test_oracle_boxes_round_trip_exactly_beside_the_ground_truth(tmp_path):
    seq = _labelled()
    loaded = load_sequence(save_sequence(seq, tmp_path / "seq"))
    assert loaded == seq
    assert [b.shape for b in loaded.oracle_boxes] == [(1, 5), (3, 5), (0, 5), (2, 5)]
    for a, b in zip(loaded.oracle_boxes, seq.oracle_boxes):
        np.testing.assert_array_equal(a, b)  # bit-exact, scores included
    for a, b in zip(loaded.boxes, seq.boxes):
        np.testing.assert_array_equal(a, b)  # the exact boxes stay what they were
    assert loaded.metadata["oracle"]["identity"]["config"] == {"t": 0.5}
    assert json.loads((tmp_path / "seq" / "sequence.json").read_text())["format_version"] == 2
    # equality sees the oracle boxes: a changed score, or no oracle boxes, differ
    other = _labelled()
    other.oracle_boxes[1][2, 4] += 1e-9
    assert other != seq
    assert _labelled(oracle_boxes=False) != seq
    assert "oracle_boxes=yes" in repr(seq) and "oracle_boxes=no" in repr(_sequence())


def test_a_version_1_folder_still_loads_without_oracle_boxes(tmp_path):
    seq = _sequence()
    path = save_sequence(seq, tmp_path / "v1")
    # rewrite it as version 1 wrote it: no oracle arrays, format_version 1
    with np.load(path / "arrays.npz") as data:
        arrays = {key: data[key] for key in data.files if "oracle" not in key}
    np.savez(path / "arrays.npz", **arrays)
    header = json.loads((path / "sequence.json").read_text())
    header["format_version"] = 1
    (path / "sequence.json").write_text(json.dumps(header))
    loaded = load_sequence(path)
    assert loaded == seq and loaded.oracle_boxes is None
    header["format_version"] = 3
    (path / "sequence.json").write_text(json.dumps(header))
    with pytest.raises(SequenceFileError, match=r"format_version 3, this code reads \[1, 2\]"):
        load_sequence(path)


def test_a_version_2_folder_missing_its_oracle_arrays_is_refused(tmp_path):
    path = save_sequence(_labelled(), tmp_path / "seq")
    with np.load(path / "arrays.npz") as data:
        arrays = {key: data[key] for key in data.files if key != "oracle_box_counts"}
    np.savez(path / "arrays.npz", **arrays)
    with pytest.raises(SequenceFileError, match=r"arrays\.npz: missing arrays \['oracle_box_counts'\]"):
        load_sequence(path)


def test_slice_keeps_the_oracle_boxes_of_the_interval():
    seq = _labelled()
    part = seq.slice(100_000, 250_000)
    assert len(part.oracle_boxes) == 2
    np.testing.assert_array_equal(part.oracle_boxes[0], seq.oracle_boxes[1])
    np.testing.assert_array_equal(part.oracle_boxes[1], seq.oracle_boxes[2])
    assert _sequence().slice(100_000, 250_000).oracle_boxes is None


def test_label_boxes_gives_the_asked_source_or_says_how_to_get_it():
    seq = _labelled()
    oracle = seq.label_boxes()
    assert [b.shape for b in oracle] == [(1, 4), (3, 4), (0, 4), (2, 4)]
    for got, full in zip(oracle, seq.oracle_boxes):
        np.testing.assert_array_equal(got, full[:, :4])  # the score column dropped
    for got, exact in zip(seq.label_boxes("ground_truth"), seq.boxes):
        np.testing.assert_array_equal(got, exact)
    with pytest.raises(
        ValueError, match="'unit-seq' has no oracle boxes: label it first with snn_cl.labels.label_sequence"
    ):
        _sequence().label_boxes("oracle")
    with pytest.raises(ValueError, match="'unit-seq' has no ground-truth boxes"):
        _sequence(with_boxes=False).label_boxes("ground_truth")
    with pytest.raises(ValueError, match="source must be 'oracle' or 'ground_truth', got 'yolo'"):
        seq.label_boxes("yolo")


def test_bad_oracle_boxes_are_refused_naming_the_frame():
    seq = _sequence()
    args = (seq.events, seq.sensor_size, seq.frames, seq.frame_times, None, None, {}, "s")
    with pytest.raises(ValueError, match=r"one \[k, 5\] array per frame \(4\), got 3"):
        Sequence(*args, _oracle_boxes()[:3])
    bad = _oracle_boxes()
    bad[1] = bad[1][:, :4]
    with pytest.raises(ValueError, match=r"oracle_boxes of frame 1 must be \[k, 5\]"):
        Sequence(*args, bad)
    bad = _oracle_boxes()
    bad[3][0, 2] = bad[3][0, 0] - 1
    with pytest.raises(ValueError, match="oracle_boxes of frame 3 must have x2 >= x1"):
        Sequence(*args, bad)
