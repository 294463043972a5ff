"""Longer learning, as the paper had: flights joined into one learning sequence, the long configs."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from snn_cl.app import CONFIG_DIR, ConfigError, check_config, sequence_loaders
from snn_cl.data.sequence import Sequence, concatenate_sequences, load_sequence, save_sequence
from snn_cl.events.types import SensorSize, make_events
from snn_cl.learn.loop import InputSettings, prepare_input

PERIOD = 100_000  # µs between frames (10 fps, as vtest-drone)


def _part(seed, n_frames=6, frame_size=(40, 30), sensor=(32, 24), name=None, labelled=True, oracle="fixed"):
    """A small labelled part as a builder makes it: frames from t = 0, events in (0, last frame]."""
    rng = np.random.default_rng(seed)
    width, height = sensor
    times = np.arange(n_frames, dtype=np.int64) * PERIOD
    n = 400 + 50 * seed
    t = np.sort(rng.integers(1, max(int(times[-1]), PERIOD) + 1, n))
    events = make_events(t, rng.integers(0, width, n), rng.integers(0, height, n), rng.integers(0, 2, n))
    frames = rng.integers(0, 256, (n_frames, frame_size[1], frame_size[0], 3), dtype=np.uint8)
    boxes = [rng.uniform(0, 8, (k % 3, 4)) + np.array([0, 0, 8, 8]) for k in range(n_frames)]
    oracle_boxes = None
    meta = {"builder": "unit", "seed": int(seed), "build_time_s": 1.5}
    if labelled:
        oracle_boxes = [np.hstack([b + 0.5, np.full((len(b), 1), 0.9)]) for b in boxes]
        meta["oracle"] = {"identity": {"oracle": oracle}, "ms_per_frame": 3.0}
    return Sequence(
        events, SensorSize(width, height), frames, times, boxes, None, meta, name or f"part-{seed}", oracle_boxes
    )


def test_concatenation_keeps_every_event_frame_and_box_in_order_with_times_increasing_across_parts():
    parts = [_part(0), _part(1, n_frames=4), _part(2, n_frames=5)]
    joined = concatenate_sequences(parts, name="long")
    assert joined.name == "long" and joined.sensor_size == parts[0].sensor_size
    assert joined.events.size == sum(p.events.size for p in parts)
    assert joined.n_frames == sum(p.n_frames for p in parts) and joined.frames.shape[0] == joined.n_frames
    assert np.all(np.diff(joined.frame_times) > 0) and np.all(np.diff(joined.events["t"]) >= 0)
    e0 = f0 = 0
    previous_end = -1
    for part, info in zip(parts, joined.metadata["parts"]):
        shift = info["time_shift_us"]
        events = joined.events[e0 : e0 + part.events.size]
        frames = slice(f0, f0 + part.n_frames)
        # each part's own events, frames and labels, shifted by one offset
        np.testing.assert_array_equal(events["t"] - shift, part.events["t"])
        for column in ("x", "y", "p"):
            np.testing.assert_array_equal(events[column], part.events[column])
        np.testing.assert_array_equal(joined.frame_times[frames] - shift, part.frame_times)
        np.testing.assert_array_equal(joined.frames[frames], part.frames)
        np.testing.assert_array_equal(joined.frame_to_sensor[frames], part.frame_to_sensor)
        for got, want in zip(joined.boxes[frames], part.boxes):
            np.testing.assert_array_equal(got, want)
        for got, want in zip(joined.oracle_boxes[frames], part.oracle_boxes):
            np.testing.assert_array_equal(got, want)
        # strictly after everything of the previous part: one frame period after its last frame
        start = min(int(events["t"][0]), int(joined.frame_times[f0]))
        assert start > previous_end
        if previous_end >= 0:
            assert int(joined.frame_times[f0]) == previous_end + PERIOD
        previous_end = max(int(events["t"][-1]), int(joined.frame_times[f0 + part.n_frames - 1]))
        assert info["name"] == part.name and info["content_digest"] == part.content_digest()
        assert info["metadata"]["seed"] == part.metadata["seed"]
        assert (info["n_frames"], info["n_events"]) == (part.n_frames, part.events.size)
        e0, f0 = e0 + part.events.size, f0 + part.n_frames
    assert joined.metadata["gaps_us"] == [PERIOD, PERIOD]
    assert joined.metadata["oracle"]["identity"] == {"oracle": "fixed"}
    assert joined.duration_us == sum(p.duration_us for p in parts) + 2 * PERIOD
    # the label source the learner reads: each part's oracle boxes, in order
    assert len(joined.label_boxes("oracle")) == joined.n_frames


def test_each_part_keeps_its_steps_relative_to_its_labels_in_the_learners_schedule():
    parts = [_part(0), _part(1)]
    joined = prepare_input(concatenate_sequences(parts), InputSettings(downsample=1, dt_us=5000))
    alone = [prepare_input(p, InputSettings(downsample=1, dt_us=5000)) for p in parts]
    shift_steps = concatenate_sequences(parts).metadata["parts"][1]["time_shift_us"] // 5000
    assert shift_steps * 5000 == concatenate_sequences(parts).metadata["parts"][1]["time_shift_us"]  # a whole step
    np.testing.assert_array_equal(joined.label_steps[: parts[0].n_frames], alone[0].label_steps)
    np.testing.assert_array_equal(joined.label_steps[parts[0].n_frames :] - shift_steps, alone[1].label_steps)
    # 500 ms each (101 steps alone), 100 ms between them
    assert (alone[0].n_steps, joined.n_steps) == (101, 2 * 101 - 1 + 20)


def test_parts_of_other_frame_sizes_are_resized_and_their_boxes_still_map_to_the_same_sensor_pixels():
    a, b = _part(0, frame_size=(40, 30)), _part(1, frame_size=(44, 33))
    joined = concatenate_sequences([a, b])
    assert joined.frames.shape[1:] == (30, 40, 3)
    k = a.n_frames + 2  # a frame of the second part
    whole = joined.frame_boxes_to_sensor([[0, 0, 40, 30]], k)
    np.testing.assert_allclose(whole, b.frame_boxes_to_sensor([[0, 0, 44, 33]], 2))
    np.testing.assert_allclose(whole, [[0, 0, 32, 24]])
    assert [info["frame_shape"] for info in joined.metadata["parts"]] == [[30, 40, 3], [33, 44, 3]]


def test_the_digest_differs_from_every_part_is_stable_and_survives_a_round_trip(tmp_path):
    parts = [_part(0), _part(1)]
    joined = concatenate_sequences(parts, name="long")
    digest = joined.content_digest()
    assert digest not in {p.content_digest() for p in parts}
    assert concatenate_sequences([_part(0), _part(1)], name="long").content_digest() == digest
    assert concatenate_sequences(parts[::-1], name="long").content_digest() != digest  # order is content
    # wall-clock figures (a part's build time) are not content
    slower = _part(1)
    slower.metadata["build_time_s"] = 99.0
    assert concatenate_sequences([parts[0], slower], name="long").content_digest() == digest
    loaded = load_sequence(save_sequence(joined, tmp_path / "long"))
    assert loaded == joined and loaded.content_digest() == digest


def test_parts_that_do_not_fit_together_are_refused_naming_them():
    with pytest.raises(ValueError, match=r"different sensor sizes: 'a' 32x24, 'b' 30x24"):
        concatenate_sequences([_part(0, name="a"), _part(1, sensor=(30, 24), name="b")])
    with pytest.raises(ValueError, match=r"some have oracle boxes and some do not: 'a' has them, 'b' has none"):
        concatenate_sequences([_part(0, name="a"), _part(1, name="b", labelled=False)])
    with pytest.raises(ValueError, match=r"labelled by different oracles: 'a' fixed, 'b' other"):
        concatenate_sequences([_part(0, name="a"), _part(1, name="b", oracle="other")])
    with pytest.raises(ValueError, match="at least one sequence"):
        concatenate_sequences([])
    with pytest.raises(ValueError, match="gap_us must be None or an integer >= 1"):
        concatenate_sequences([_part(0), _part(1)], gap_us=0)
    one_frame = _part(0, n_frames=1, name="still")
    with pytest.raises(ValueError, match="'still' has 1 frame"):
        concatenate_sequences([one_frame, _part(1)])
    joined = concatenate_sequences([one_frame, _part(1)], gap_us=5000)
    assert int(joined.frame_times[1]) == int(one_frame.events["t"][-1]) + 5000


def _compose(*overrides):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


def _seed_set(entries) -> set:
    return {s for e in entries for s in ([e] if isinstance(e, int) else list(e))}


def test_the_long_configs_compose_and_pass_the_checks():
    standard = _compose()
    long = _compose("data=vtest_drone_long")
    check_config(long)
    seeds = list(long.data.trajectory_seeds)
    assert list(long.data.sequences) == [0, 1, 2, 0, 1, 2] and seeds[3:] == [0, 1, 2]
    assert [len(s) for s in seeds[:3]] == [5, 5, 5]
    assert [s[0] for s in seeds[:3]] == [0, 1, 2]  # each long sequence starts with the benchmark's flight
    # learn on the long third j, test on the standard third j + 1: the standard folds
    std_folds = [list(f) for f in standard.data.folds]
    for (learn, test), (std_learn, std_test) in zip(long.data.folds, std_folds):
        assert long.data.sequences[learn] == std_learn and list(seeds[learn])[0] == std_learn
        assert long.data.sequences[test] == std_test and seeds[test] == std_test
    tune = _compose("data=vtest_drone_long_tune")
    check_config(tune)
    tune_seeds = list(tune.data.trajectory_seeds)
    assert tune_seeds[3:] == [100, 101, 102] and [s[0] for s in tune_seeds[:3]] == [100, 101, 102]
    new_long, new_tune = _seed_set(seeds) - {0, 1, 2}, _seed_set(tune_seeds) - {100, 101, 102}
    assert len(new_long) == len(new_tune) == 12  # other trajectories than the benchmark's and the tuning split's
    assert not (new_long | new_tune) & {0, 1, 2, 100, 101, 102} and not new_long & new_tune
    assert [list(f) for f in tune.data.folds] == [list(f) for f in long.data.folds]
    paper = _compose("data=synthetic_paper")
    check_config(paper)
    assert paper.oracle.name == "ground-truth" and paper.data.duration_s == 120.0 and paper.data.n_people == 1
    assert list(paper.data.sequences) == [0, 1, 2] and [list(f) for f in paper.data.folds] == std_folds


@pytest.mark.parametrize(
    "override, match",
    [
        ("data.trajectory_seeds=[[0,300],[],2]", "data.trajectory_seeds: expected null or a non-empty list"),
        ("data.trajectory_seeds=[[0,-1],1,2]", "data.trajectory_seeds: expected null or a non-empty list"),
        ("data.trajectory_seeds=[[0,300],1]", r"data\.trajectory_seeds: expected one seed per entry"),
    ],
)
def test_bad_lists_of_trajectory_seeds_are_refused_naming_the_key(override, match):
    with pytest.raises(ConfigError, match=match):
        check_config(_compose(override))


def test_a_list_of_trajectory_seeds_loads_the_flights_joined_into_one_sequence(monkeypatch):
    import snn_cl.pipeline as pipeline

    flown = []

    def fake_load(index, cache_dir=None, params=None, progress=True, oracle=None, trajectory_seed=None, **_):
        flown.append((index, trajectory_seed))
        seed = index if trajectory_seed is None else trajectory_seed
        return _part(seed % 7, n_frames=3 + index, name=f"vtest-drone-{index}-t{seed}", oracle="ground-truth")

    monkeypatch.setattr(pipeline, "load_vtest_drone", fake_load)
    cfg = _compose("oracle=ground_truth", "progress=false", "data.trajectory_seeds=[[1,310,311],1,2]")
    check_config(cfg)
    loaders = sequence_loaders(cfg)
    long, standard = loaders[0](), loaders[1]()
    assert flown == [(0, 1), (0, 310), (0, 311), (1, 1)]
    parts = [fake_load(0, trajectory_seed=s) for s in (1, 310, 311)]
    assert long.name == "vtest-drone-0-t1+310+311"
    assert long.n_frames == 9 and long.events.size == sum(p.events.size for p in parts)
    assert long.duration_us == sum(p.duration_us for p in parts) + 2 * PERIOD
    assert [info["metadata"]["seed"] for info in long.metadata["parts"]] == [p.metadata["seed"] for p in parts]
    assert standard.name == "vtest-drone-1-t1" and "parts" not in standard.metadata


@pytest.mark.parametrize("data", ["vtest_drone_long", "synthetic_paper"])
def test_the_command_line_composes_the_long_configs(data, tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "snn_cl", f"data={data}", "--cfg", "job"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "trajectory_seeds:" in proc.stdout if data == "vtest_drone_long" else "duration_s: 120.0" in proc.stdout
