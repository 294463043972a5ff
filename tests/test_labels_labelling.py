"""Labelling sequences and videos with an oracle: frame -> sensor mapping, clipping, the cache, the CLI."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from snn_cl.cli import label as label_cli
from snn_cl.data.sequence import Sequence, save_sequence
from snn_cl.events.types import SensorSize, make_events
from snn_cl.labels import labelling
from snn_cl.labels.base import PersonOracle, empty_boxes
from snn_cl.labels.labelling import (
    LABEL_CODE_VERSION,
    label_cache_key,
    label_sequence,
    label_video,
    resolve_oracle,
    sequence_identity,
)

SENSOR = SensorSize(40, 30)


class BrightOracle(PersonOracle):
    """One box around the pixels whose green value exceeds ``threshold``; score = their share of
    the frame.  Counts its calls."""

    name = "bright"

    def __init__(self, threshold=128, weights="w0"):
        self.threshold = threshold
        self.weights = weights
        self.calls = 0

    def config(self):
        return {"threshold": self.threshold}

    def weights_sha256(self):
        return self.weights

    def _detect(self, rgb):
        self.calls += 1
        mask = rgb[..., 1] > self.threshold
        if not mask.any():
            return empty_boxes()
        rows, cols = np.nonzero(mask)
        return np.array([[cols.min(), rows.min(), cols.max() + 1, rows.max() + 1, mask.mean()]])


class SequenceBoxesOracle(PersonOracle):
    """Like the ground-truth oracle: reads the exact boxes (in frame pixels), score 1."""

    name = "exact"
    reads = "sequence"

    def config(self):
        return {}

    def _detect(self, rgb):
        raise AssertionError("an oracle that reads the sequence is never shown frames")

    def boxes_for(self, sequence, k):
        boxes = sequence.sensor_boxes_to_frame(sequence.boxes[k], k)
        return np.column_stack([boxes, np.ones(len(boxes))])


def _frames():
    """Three 80x60 RGB frames (twice the 40x30 sensor): a bright rectangle per frame, none in the last."""
    frames = np.zeros((3, 60, 80, 3), np.uint8)
    frames[0, 10:30, 20:50, 1] = 200  # rows 10..29, cols 20..49 -> frame box (20, 10, 50, 30)
    frames[1, 40:60, 70:80, 1] = 255  # at the bottom-right corner
    return frames


def _sequence(frame_to_sensor=None, metadata=None, name="tiny"):
    events = make_events([1000, 60_000, 150_000], [1, 2, 3], [1, 2, 3], [1, 0, 1])
    boxes = [np.array([[10.0, 5.0, 25.0, 15.0]]), np.zeros((0, 4)), np.array([[0.0, 0.0, 4.0, 8.0]])]
    return Sequence(
        events, SENSOR, _frames(), np.array([0, 100_000, 200_000]), boxes, frame_to_sensor, metadata or {}, name
    )


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    """The default label cache lives in this test's folder."""
    monkeypatch.setenv("SNN_CL_CACHE", str(tmp_path / "user-cache"))


def test_boxes_are_mapped_to_sensor_pixels_with_their_scores(tmp_path):
    seq = _sequence()
    oracle = BrightOracle()
    labelled = label_sequence(seq, oracle, cache_dir=tmp_path, progress=False)
    # frame -> sensor is the scale 0.5 (80x60 frames, 40x30 sensor)
    np.testing.assert_allclose(labelled.oracle_boxes[0], [[10.0, 5.0, 25.0, 15.0, 600 / 4800]])
    np.testing.assert_allclose(labelled.oracle_boxes[1], [[35.0, 20.0, 40.0, 30.0, 200 / 4800]])
    assert labelled.oracle_boxes[2].shape == (0, 5)
    assert oracle.calls == 3
    # the rest of the sequence is unchanged; the exact boxes stay the ground truth
    assert labelled.events is seq.events and labelled.frames is seq.frames
    for a, b in zip(labelled.boxes, seq.boxes):
        np.testing.assert_array_equal(a, b)
    assert seq.oracle_boxes is None  # the input is not modified
    meta = labelled.metadata["oracle"]
    assert meta["identity"] == {"oracle": "bright", "config": {"threshold": 128}, "weights_sha256": "w0"}
    assert meta["cache_key"] == label_cache_key(seq, oracle) and meta["code_version"] == LABEL_CODE_VERSION
    assert meta["input"] == "frames" and meta["ms_per_frame"] >= 0
    # saved and loaded exactly, metadata included
    assert Sequence.load(labelled.save(tmp_path / "seq")) == labelled


def test_boxes_are_clipped_to_the_sensor_and_dropped_when_outside():
    # frame -> sensor: scale 0.5, then 12 px to the left: the frame-0 box (20..50) lands on -2..13
    # (clipped to 0..13); frame 1's box (70..80) lands on 23..28 and is kept; a map pushing frame 2
    # far away does not matter (nothing found there)
    affine = np.array([[[0.5, 0, -12.0], [0, 0.5, 0]], [[0.5, 0, -12.0], [0, 0.5, 0]], [[0.5, 0, 99.0], [0, 0.5, 0]]])
    labelled = label_sequence(_sequence(affine), BrightOracle(), cache_dir=None, progress=False)
    np.testing.assert_allclose(labelled.oracle_boxes[0][:, :4], [[0.0, 5.0, 13.0, 15.0]])
    np.testing.assert_allclose(labelled.oracle_boxes[1][:, :4], [[23.0, 20.0, 28.0, 30.0]])
    # pushed wholly off the sensor: dropped, not kept as a box of zero width
    off = affine.copy()
    off[0, 0, 2] = -60.0
    gone = label_sequence(_sequence(off), BrightOracle(), progress=False)
    assert gone.oracle_boxes[0].shape == (0, 5)


def test_a_second_call_reads_the_cache_and_never_runs_the_oracle(tmp_path):
    seq = _sequence()
    first = BrightOracle()
    labelled = label_sequence(seq, first, progress=False)
    (entry,) = (tmp_path / "user-cache" / "labels").iterdir()  # the default: <cache_dir()>/labels
    assert entry.name == f"tiny-{label_cache_key(seq, first)[:16]}.npz"
    again = BrightOracle()
    assert label_sequence(seq, again, progress=False) == labelled  # timing included: stored with the boxes
    assert again.calls == 0
    # the same frames in another Sequence object (no build hash): the same key
    assert label_sequence(_sequence(), again, progress=False) == labelled and again.calls == 0
    label_sequence(seq, again, progress=False, refresh=True)
    assert again.calls == 3


@pytest.mark.parametrize("change", ["threshold", "weights", "frame pixel", "frame time"])
def test_a_changed_oracle_or_input_misses_the_cache(tmp_path, change):
    seq = _sequence()
    label_sequence(seq, BrightOracle(), cache_dir=tmp_path, progress=False)
    oracle = BrightOracle(
        threshold=100 if change == "threshold" else 128, weights="w1" if change == "weights" else "w0"
    )
    if change == "frame pixel":
        seq.frames[2, 0, 0, 1] = 255
    if change == "frame time":
        seq = Sequence(seq.events, SENSOR, seq.frames, np.array([0, 100_000, 200_001]), seq.boxes, None, {}, "tiny")
    labelled = label_sequence(seq, oracle, cache_dir=tmp_path, progress=False)
    assert oracle.calls == 3
    assert len(list(tmp_path.iterdir())) == 2
    if change == "frame pixel":  # the new pixel is found: the boxes are the new frame's
        np.testing.assert_allclose(labelled.oracle_boxes[2][:, :4], [[0.0, 0.0, 0.5, 0.5]])


def test_a_built_sequence_is_keyed_by_its_build_hash_and_frame_times():
    built = _sequence(metadata={"build_hash": "ab" * 32})
    identity = sequence_identity(built)
    assert identity["build_hash"] == "ab" * 32 and set(identity) == {"build_hash", "frame_times_sha256"}
    # a slice keeps the build hash in its metadata but holds other frames: another key
    oracle = BrightOracle()
    assert label_cache_key(built.slice(0, 150_000), oracle) != label_cache_key(built, oracle)
    # without a build hash the frames' bytes decide
    assert set(sequence_identity(_sequence())) == {"frames_sha256"}


def test_a_damaged_cache_entry_is_recomputed(tmp_path):
    seq = _sequence()
    labelled = label_sequence(seq, BrightOracle(), cache_dir=tmp_path, progress=False)
    (entry,) = tmp_path.iterdir()
    entry.write_bytes(b"truncated")
    oracle = BrightOracle()
    assert (
        label_sequence(seq, oracle, cache_dir=tmp_path, progress=False).oracle_boxes[0].tolist()
        == labelled.oracle_boxes[0].tolist()
    )
    assert oracle.calls == 3
    with np.load(entry) as data:  # replaced by a good entry
        assert str(data["key"]) == label_cache_key(seq, oracle)


def test_an_oracle_that_reads_the_sequence_gets_it_instead_of_frames(tmp_path):
    seq = _sequence()
    bare = Sequence(seq.events, SENSOR, None, seq.frame_times, seq.boxes, None, {}, "bare")
    labelled = label_sequence(bare, SequenceBoxesOracle(), cache_dir=tmp_path, progress=False)
    for found, exact in zip(labelled.oracle_boxes, seq.boxes):
        np.testing.assert_allclose(found[:, :4], exact)
        assert np.all(found[:, 4] == 1.0)
    assert labelled.metadata["oracle"]["input"] == "sequence"
    assert "boxes_sha256" in sequence_identity(bare, SequenceBoxesOracle())


def test_bad_input_is_refused_with_a_clear_message():
    seq = _sequence()
    bare = Sequence(seq.events, SENSOR, None, seq.frame_times, name="bare")
    with pytest.raises(ValueError, match="'bare' has no RGB frames for the oracle 'bright' to label"):
        label_sequence(bare, BrightOracle(), progress=False)
    with pytest.raises(TypeError, match="oracle must be a snn_cl.labels.PersonOracle, got function"):
        label_sequence(seq, lambda rgb: [], progress=False)
    with pytest.raises(TypeError, match="sequence must be a snn_cl.data.Sequence, got dict"):
        label_sequence({}, BrightOracle(), progress=False)
    oracle = BrightOracle()
    assert resolve_oracle(oracle) is oracle and resolve_oracle(None) is None
    with pytest.raises(TypeError, match="oracle must be a name, a PersonOracle or None, got int"):
        resolve_oracle(3)


# ----------------------------------------------------------------------------------- videos
@pytest.fixture
def video(tmp_path):
    """A 4-frame lossless video (PNG codec) of _frames() plus a dark one, 5 fps."""
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"png "), 5.0, (80, 60))
    assert writer.isOpened()
    frames = np.concatenate([_frames(), np.zeros((1, 60, 80, 3), np.uint8)])
    for frame in frames:
        writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    writer.release()
    return path


@pytest.mark.parametrize("suffix", [".json", ".npz"])
def test_label_video_writes_frame_pixel_boxes_to_the_named_file(video, tmp_path, suffix):
    out = tmp_path / "out" / f"labels{suffix}"
    labels = label_video(video, BrightOracle(), out, progress=False)
    np.testing.assert_array_equal(labels.frame_indices, [0, 1, 2, 3])
    np.testing.assert_array_equal(labels.frame_times_us, [0, 200_000, 400_000, 600_000])
    np.testing.assert_allclose(labels.boxes[0], [[20, 10, 50, 30, 600 / 4800]])  # frame pixels, unscaled
    np.testing.assert_allclose(labels.boxes[1], [[70, 40, 80, 60, 200 / 4800]])
    assert [len(b) for b in labels.boxes] == [1, 1, 0, 0]
    if suffix == ".json":
        document = json.loads(out.read_text())
        assert document["oracle"]["config"] == {"threshold": 128}
        assert [f["index"] for f in document["frames"]] == [0, 1, 2, 3]
        assert document["frames"][1]["boxes"] == labels.boxes[1].tolist()  # exact floats
    else:
        with np.load(out) as data:
            np.testing.assert_array_equal(data["counts"], [1, 1, 0, 0])
            np.testing.assert_array_equal(data["boxes"], np.concatenate(labels.boxes))
            assert json.loads(str(data["oracle"]))["oracle"] == "bright"
    assert sorted(p.name for p in out.parent.iterdir()) == [out.name]  # written atomically
    part = label_video(video, BrightOracle(), progress=False, frame_range=(1, 3))
    np.testing.assert_array_equal(part.frame_indices, [1, 2])


def test_label_video_refuses_bad_input(video, tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.avi: no such video file"):
        label_video(tmp_path / "missing.avi", BrightOracle(), progress=False)
    with pytest.raises(ValueError, match="must be a .npz or .json file"):
        label_video(video, BrightOracle(), tmp_path / "labels.csv", progress=False)
    text = tmp_path / "notes.txt"
    text.write_text("not a video")
    with pytest.raises(ValueError, match="OpenCV cannot open this file as a video"):
        label_video(text, BrightOracle(), progress=False)


# ----------------------------------------------------------------------------------- command line
@pytest.fixture
def fake_registry(monkeypatch):
    """``--oracle bright`` (with ``--set threshold=N``) resolves to a BrightOracle."""
    made = []

    def resolve(name, **params):
        assert name == "bright"
        made.append(BrightOracle(**params))
        return made[-1]

    monkeypatch.setattr(labelling, "resolve_oracle", resolve)
    return made


def test_command_line_labels_a_folder_prints_people_and_uses_the_cache(tmp_path, fake_registry, capsys):
    from snn_cl.cli import main as cli_main

    folder = save_sequence(_sequence(), tmp_path / "seq")
    args = [
        "label",
        str(folder),
        "--oracle",
        "bright",
        "--cache-dir",
        str(tmp_path / "cache"),
        "--no-progress",
        "--per-frame",
        "--out",
        str(tmp_path / "labelled"),
    ]
    assert cli_main(args) == 0
    out = capsys.readouterr().out
    assert "tiny: 3 frames labelled by bright: people per frame mean 0.67, min 0, max 1; oracle " in out
    assert "ms per frame" in out and "people per frame: 1 1 0" in out
    assert Sequence.load(tmp_path / "labelled").oracle_boxes[1].shape == (1, 5)
    assert cli_main(args) == 0
    assert fake_registry[-1].calls == 0 and "read from the cache" in capsys.readouterr().out
    assert cli_main(args[:4] + ["--set", "threshold=100", "--no-progress"]) == 0
    assert fake_registry[-1].threshold == 100 and fake_registry[-1].calls == 3


@pytest.mark.parametrize("flags,tile", [([], None), (["--tile"], True), (["--tile", "2", "3"], (2, 3))])
def test_command_line_tile_flag_becomes_the_registry_tile_parameter(tmp_path, monkeypatch, flags, tile):
    seen = []

    def resolve(name, **params):
        seen.append(params)
        return BrightOracle()

    monkeypatch.setattr(labelling, "resolve_oracle", resolve)
    folder = save_sequence(_sequence(), tmp_path / "seq")
    assert label_cli.main([str(folder), "--oracle", "yolov3-tiny", "--no-progress", *flags]) == 0
    assert seen == [{} if tile is None else {"tile": tile}]


def test_default_with_parameters_is_the_default_oracle_so_parameterised(monkeypatch):
    from snn_cl.labels import registry

    made = []
    monkeypatch.setattr(registry, "make_oracle", lambda name, **params: made.append((name, params)) or BrightOracle())
    resolve_oracle("default", tile=True)
    resolve_oracle("hog", hit_threshold=0.5)
    assert made == [(registry.DEFAULT_ORACLE, {"tile": True}), ("hog", {"hit_threshold": 0.5})]


def test_the_registry_ground_truth_oracle_labels_a_sequence_with_its_exact_boxes(tmp_path):
    seq = _sequence()
    oracle = resolve_oracle("ground-truth")
    assert oracle.needs_sequence
    labelled = label_sequence(seq, oracle, cache_dir=tmp_path, progress=False)
    for found, exact in zip(labelled.oracle_boxes, seq.boxes):
        np.testing.assert_allclose(found[:, :4], exact)
    assert labelled.metadata["oracle"]["identity"]["oracle"] == oracle.name


def test_command_line_labels_a_video_into_a_json_file(video, tmp_path, fake_registry, capsys):
    out = tmp_path / "v.json"
    assert label_cli.main([str(video), "--oracle", "bright", "--out", str(out), "--no-progress"]) == 0
    assert "4 frames labelled by bright: people per frame mean 0.50, min 0, max 1" in capsys.readouterr().out
    assert len(json.loads(out.read_text())["frames"]) == 4


@pytest.mark.parametrize(
    "source,message",
    [
        ("missing-folder", "missing-folder: no such sequence folder or video file"),
        ("vtest-drone:5", "expected vtest-drone:K with K = 0, 1 or 2"),
    ],
)
def test_command_line_refuses_a_missing_source_with_one_line_and_exit_code_2(
    tmp_path, monkeypatch, capsys, source, message
):
    from snn_cl.cli import main as cli_main

    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        cli_main(["label", source, "--oracle", "bright"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and err.count("\n") == 1


def test_command_line_refuses_a_damaged_folder(tmp_path, fake_registry, capsys):
    folder = save_sequence(_sequence(), tmp_path / "seq")
    (folder / "arrays.npz").unlink()
    with pytest.raises(SystemExit) as exit_info:
        label_cli.main([str(folder), "--oracle", "bright", "--no-progress"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "arrays.npz: missing file" in err and err.count("\n") == 1


def test_command_line_refuses_an_oracle_that_cannot_be_made(tmp_path, monkeypatch, capsys):
    def resolve(name, **params):
        raise ValueError(f"unknown oracle {name!r}")

    monkeypatch.setattr(labelling, "resolve_oracle", resolve)
    folder = save_sequence(_sequence(), tmp_path / "seq")
    with pytest.raises(SystemExit) as exit_info:
        label_cli.main([str(folder), "--oracle", "nope"])
    assert exit_info.value.code == 2
    assert capsys.readouterr().err == "error: oracle 'nope': unknown oracle 'nope'\n"
