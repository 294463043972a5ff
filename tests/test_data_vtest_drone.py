"""The virtual-drone trajectory, crop geometry and a short vtest-drone build (never the full benchmark)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from snn_cl.cli import vtest_drone as vtest_drone_cli
from snn_cl.data import vtest_drone
from snn_cl.data.trajectory import crop_window, smooth_crop_trajectory
from snn_cl.data.vtest_drone import VtestDroneParams, build_vtest_drone_sequence
from snn_cl.events.emulator import EmulatorParams
from snn_cl.labels.base import PersonOracle
from snn_cl.pipeline import build_vtest_drone, load_vtest_drone

SMALL = VtestDroneParams(sensor_width=173, sensor_height=130, flow_preset="fast")
FRAME_BOX = (10.0, 20.0, 110.0, 220.0, 0.9)


class FixedBoxOracle(PersonOracle):
    """Finds one fixed box (frame pixels) in every frame; counts its calls."""

    name = "fixed-box"

    def __init__(self):
        self.calls = 0

    def config(self):
        return {"box": list(FRAME_BOX)}

    def _detect(self, rgb):
        self.calls += 1
        return np.array([FRAME_BOX])


def _fake_registry(monkeypatch):
    """Oracle names resolve to a new FixedBoxOracle (the real registry is not needed here)."""
    from snn_cl.labels import labelling

    made = []

    def resolve(oracle, **params):
        if oracle is None or isinstance(oracle, PersonOracle):
            return oracle
        made.append(FixedBoxOracle())
        return made[-1]

    monkeypatch.setattr(labelling, "resolve_oracle", resolve)
    return made


@pytest.fixture(scope="module")
def vtest_path():
    from snn_cl.assets import AssetError, asset_path

    try:
        return asset_path("vtest.avi", download=False)
    except AssetError as exc:
        pytest.skip(str(exc))


@pytest.fixture(scope="module")
def short_sequence(vtest_path):
    return build_vtest_drone_sequence((100, 110), seed=3, params=SMALL, video=vtest_path, progress=False)


# ----------------------------------------------------------------------------- trajectory
@pytest.mark.parametrize("seed,speed", [(0, 17.0), (1, 17.0), (2, 10.0), (3, 40.0)])
def test_trajectory_stays_inside_and_realises_the_pan_speed(seed, speed):
    tr = smooth_crop_trajectory(26.4, (768, 576), (346, 260), pan_speed_px_s=speed, zoom_range=(1.1, 1.8), seed=seed)
    assert tr.x0.min() >= 0 and tr.y0.min() >= 0
    assert (tr.x0 + tr.width).max() <= 768 + 1e-9 and (tr.y0 + tr.height).max() <= 576 + 1e-9
    np.testing.assert_allclose(tr.height / tr.width, 260 / 346)
    zoom = tr.zoom_at(tr.times_s)
    assert zoom.min() >= 1.1 - 1e-9 and zoom.max() <= 1.8 + 1e-9
    assert tr.summary()["pan_speed_median_px_s"] == pytest.approx(speed, rel=2e-3)


def test_trajectory_is_smooth_and_seeded():
    tr = smooth_crop_trajectory(26.4, (768, 576), (346, 260), seed=0)
    t = np.arange(0, 26.4, 0.01)
    w = tr.window_at(t)
    centre = w[:, :2] + w[:, 2:] / 2
    accel = np.abs(np.diff(centre, n=2, axis=0)) / 0.01**2
    assert accel.max() < 60.0  # px/s²: no jumps, no jerks (a 17 px/s pan turning smoothly)
    same = smooth_crop_trajectory(26.4, (768, 576), (346, 260), seed=0)
    np.testing.assert_array_equal(same.x0, tr.x0)
    other = smooth_crop_trajectory(26.4, (768, 576), (346, 260), seed=1)
    assert np.abs(other.x0 - tr.x0).max() > 20.0


def test_pan_speed_below_the_zoom_floor_warns():
    with pytest.warns(UserWarning, match="zooming over"):
        tr = smooth_crop_trajectory(26.4, (768, 576), (346, 260), pan_speed_px_s=1.0, seed=2)
    static = smooth_crop_trajectory(10.0, (768, 576), (346, 260), pan_speed_px_s=0.0, zoom_range=(1.3, 1.3))
    assert static.centre_speed().max() == 0.0 and tr.centre_speed().max() > 0.0


@pytest.mark.parametrize("source_size", [(346, 260), (554, 416)])  # no room, 0.4 px of room
def test_no_room_to_pan_warns_and_gives_a_still_window_not_nan_or_vibration(source_size):
    with pytest.warns(UserWarning, match="room to pan"):
        tr = smooth_crop_trajectory(5.0, source_size, (346, 260), pan_speed_px_s=25.0, zoom_range=(1.0, 1.0))
    assert np.isfinite(tr.x0).all() and np.isfinite(tr.y0).all()
    assert tr.centre_speed().max() == 0.0


def test_trajectory_validates_its_parameters():
    with pytest.raises(ValueError, match="zoom_range"):
        smooth_crop_trajectory(5.0, (768, 576), (346, 260), zoom_range=(0.9, 1.2))
    with pytest.raises(ValueError, match="pan_speed_px_s"):
        smooth_crop_trajectory(5.0, (768, 576), (346, 260), pan_speed_px_s=-1.0)
    with pytest.raises(ValueError, match="duration_s"):
        smooth_crop_trajectory(0.0, (768, 576), (346, 260))


def test_crop_window_geometry_is_exact():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (120, 160), dtype=np.uint8)
    # unit scale at an integer position is a plain crop
    np.testing.assert_array_equal(crop_window(image, (10, 20, 50, 40), (50, 40)), image[20:60, 10:60])
    # a half-pixel shift of a horizontal ramp reads the ramp half a pixel further
    ramp = np.tile(np.arange(160, dtype=np.float32), (120, 1))
    shifted = crop_window(ramp, (10.5, 20, 50, 40), (50, 40))
    np.testing.assert_allclose(shifted[5:-5, 5:-5], ramp[25:55, 15:55] + 0.5, atol=1e-4)
    # shrinking by 2: pixel k of the view covers source [2k, 2k+2): its centre is 2k + 0.5
    half = crop_window(ramp, (0, 0, 160, 120), (80, 60))
    expected = np.broadcast_to(2 * np.arange(80, dtype=np.float32)[10:-10] + 0.5, (40, 60))
    np.testing.assert_allclose(half[10:-10, 10:-10], expected, atol=1e-3)


# ----------------------------------------------------------------------------- short build
def test_short_build_has_events_frames_and_times(short_sequence):
    seq = short_sequence
    assert seq.sensor_size.width == 173 and seq.sensor_size.height == 130
    np.testing.assert_array_equal(seq.frame_times, np.arange(10) * 100_000)
    assert seq.events.size > 10_000
    t = seq.events["t"]
    assert t.min() > 0 and t.max() <= 900_000 and np.all(np.diff(t) >= 0)
    # the camera moves all the time: events in nearly every 5 ms step
    steps = np.bincount(t // 5000, minlength=180)[:180]
    assert (steps > 0).mean() > 0.95
    # DIS interpolation keeps the 10 Hz rhythm mild (the prototype: 1.14x with flow, 1.4x with blending)
    from snn_cl.events.flow import frame_rhythm_ratio

    assert frame_rhythm_ratio(seq.events, seq.frame_times) < 1.35
    assert 0.3 < seq.events["p"].mean() < 0.7
    assert seq.metadata["source_frames"] == [100, 110] and seq.metadata["seed"] == 3


def test_rgb_frames_are_the_native_resolution_crop_of_the_sensor_view(short_sequence, vtest_path):
    seq = short_sequence
    windows = np.array(seq.metadata["frame_windows_source_px"])
    fh, fw = seq.frames.shape[1:3]
    # one fixed size per sequence: the mean native window size, far larger than the sensor
    assert fw == round(windows[:, 2].mean()) and fw > 2.4 * 173
    np.testing.assert_allclose(seq.frame_to_sensor[:, 0, 0], 173 / fw)
    capture = cv2.VideoCapture(str(vtest_path))
    capture.set(cv2.CAP_PROP_POS_FRAMES, 0)
    for _ in range(105):
        capture.read()
    ok, bgr = capture.read()  # source frame 105 = sequence frame 5
    capture.release()
    assert ok
    k = 5
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(seq.frames[k], crop_window(rgb, windows[k], (fw, fh)))
    # the sensor view at that time shows the same content as the RGB frame, shrunk
    grey_view = crop_window(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(np.float32), windows[k], (173, 130))
    shrunk = cv2.cvtColor(cv2.resize(seq.frames[k], (173, 130), interpolation=cv2.INTER_AREA), cv2.COLOR_RGB2GRAY)
    corr = np.corrcoef(grey_view.ravel(), shrunk.astype(np.float32).ravel())[0, 1]
    assert corr > 0.99  # the window of another frame of this sequence gives 0.79-0.88
    # events of the sequence land where the view has edges (a moved window would not match)
    ev = seq.events_between(seq.frame_times[k] - 50_000, seq.frame_times[k] + 50_000)
    edges = cv2.Sobel(grey_view, cv2.CV_32F, 1, 0) ** 2 + cv2.Sobel(grey_view, cv2.CV_32F, 0, 1) ** 2
    at_events = edges[ev["y"], ev["x"]].mean()
    # 9.8 here (9.3 with EmulatorParams()); 5.1-5.7 with the window of another frame
    assert at_events > 7.0 * edges.mean()


def test_build_refuses_bad_ranges(vtest_path):
    with pytest.raises(ValueError, match="at least 2 frames"):
        build_vtest_drone_sequence((5, 6), params=SMALL, video=vtest_path, progress=False)
    with pytest.raises(ValueError, match="runs past the video's 795 frames"):
        build_vtest_drone_sequence((790, 800), params=SMALL, video=vtest_path, progress=False)
    with pytest.raises(ValueError, match="interpolation"):
        VtestDroneParams(interpolation="cubic")


def test_build_all_caches_and_reuses(tmp_path, monkeypatch, vtest_path):
    monkeypatch.setattr(vtest_drone, "VTEST_DRONE_SPLITS", ((0, 4), (4, 8), (8, 12)))
    calls = []
    real = vtest_drone.build_vtest_drone_sequence

    def counting(*args, **kwargs):
        calls.append(args[0])
        return real(*args, **kwargs)

    monkeypatch.setattr(vtest_drone, "build_vtest_drone_sequence", counting)
    params = SMALL.replace(upsample_factor=4)
    first = build_vtest_drone(
        cache_dir=tmp_path, params=params, video=vtest_path, progress=False, indices=(0, 1), oracle=None
    )
    assert calls == [(0, 4), (4, 8)]
    assert [s.metadata["seed"] for s in first] == [0, 1]
    again = build_vtest_drone(
        cache_dir=tmp_path, params=params, video=vtest_path, progress=False, indices=(0, 1), oracle=None
    )
    assert calls == [(0, 4), (4, 8)]  # reused from the cache
    assert again[0] == first[0] and again[1] == first[1]
    build_vtest_drone(
        cache_dir=tmp_path,
        params=params.replace(pan_speed_px_s=30.0),
        video=vtest_path,
        progress=False,
        indices=(0,),
        oracle=None,
    )
    assert calls == [(0, 4), (4, 8), (0, 4)]  # a different build is not served from the cache


def test_bins_set_fraction_counts_distinct_bins_after_halving():
    from snn_cl.data.vtest_drone import bins_set_fraction
    from snn_cl.events.types import SensorSize, make_events

    # 8x6 sensor -> 4x3 after halving: 2 x 3 x 4 = 24 bins per 5 ms step
    events = make_events(
        [0, 1000, 4999, 10_000, 10_001, 12_000, 14_000],
        [0, 1, 0, 7, 7, 2, 2],
        [0, 1, 1, 5, 5, 2, 2],
        [1, 1, 1, 0, 1, 1, 1],
    )
    fraction = bins_set_fraction(events, SensorSize(8, 6), dt_us=5000, steps_per_chunk=2)
    np.testing.assert_allclose(fraction, [1 / 24, 0.0, 3 / 24])


def test_command_line_builds_caches_and_reports(tmp_path, monkeypatch, capsys, vtest_path):
    monkeypatch.setattr(vtest_drone, "VTEST_DRONE_SPLITS", ((0, 3), (3, 6), (6, 9)))
    monkeypatch.setenv("SNN_CL_ASSETS", str(vtest_path.parent))
    small = SMALL.replace(upsample_factor=4)
    monkeypatch.setattr(vtest_drone, "VtestDroneParams", lambda: small)
    oracles = _fake_registry(monkeypatch)
    args = [
        "--cache-dir",
        str(tmp_path / "cache"),
        "--indices",
        "1",
        "--no-progress",
        "--preview",
        str(tmp_path / "pv"),
    ]
    assert vtest_drone_cli.main(args) == 0
    out = capsys.readouterr().out
    assert out.startswith("vtest-drone-1: ") and "M events/s" in out and "bins set per 5 ms" in out
    assert "oracle fixed-box: people per frame mean 1.00 (min 1, max 1); " in out and " ms per frame" in out
    assert oracles[-1].calls == 3
    assert (tmp_path / "pv" / "vtest-drone-1.png").is_file()
    (folder,) = [p for p in (tmp_path / "cache").iterdir() if p.name != "labels"]
    (labels,) = list((tmp_path / "cache" / "labels").iterdir())  # the boxes, cached beside the sequence
    stamp = (folder / "sequence.json").stat().st_mtime_ns
    assert vtest_drone_cli.main(args) == 0  # second run: served from the cache, not rewritten
    assert oracles[-1].calls == 0
    assert sorted((tmp_path / "cache").iterdir()) == sorted([folder, tmp_path / "cache" / "labels"])
    assert (folder / "sequence.json").stat().st_mtime_ns == stamp
    assert list((tmp_path / "cache" / "labels").iterdir()) == [labels]


def test_flow_on_the_window_region_matches_flow_on_the_full_frame(short_sequence, vtest_path):
    full = build_vtest_drone_sequence(
        (100, 110), seed=3, params=SMALL.replace(flow_region="full"), video=vtest_path, progress=False
    )
    region = short_sequence  # the default, flow_region="window"
    np.testing.assert_array_equal(region.frames, full.frames)
    assert region.events.size == pytest.approx(full.events.size, rel=0.02)
    pixels = 173 * 130

    def counts(seq):
        return np.bincount(seq.events["y"].astype(np.int64) * 173 + seq.events["x"], minlength=pixels)

    assert np.corrcoef(counts(region), counts(full))[0, 1] > 0.99


def test_events_pan_speed_correlation_reads_the_frame_windows():
    from snn_cl.data.sequence import Sequence
    from snn_cl.data.vtest_drone import _events_pan_speed_correlation
    from snn_cl.events.types import SensorSize, make_events

    # the window moves 0, 2, 6, 4 px per 100 ms (width 346 = sensor width: 1 view px per source px)
    x0 = np.cumsum([0.0, 0.0, 2.0, 6.0, 4.0])
    windows = np.stack([x0, np.zeros(5), np.full(5, 346.0), np.full(5, 260.0)], axis=1)
    per_interval = [5, 25, 65, 45]  # 5 + speed in px/s (speeds 0, 20, 60, 40): perfectly linear
    t = np.concatenate([k * 100_000 + 1 + np.arange(n) for k, n in enumerate(per_interval)])
    events = make_events(t, np.zeros(t.size), np.zeros(t.size), np.ones(t.size))
    seq = Sequence(
        events, SensorSize(346, 260), None, np.arange(5) * 100_000, metadata={"frame_windows_source_px": windows}
    )
    assert _events_pan_speed_correlation(seq) == pytest.approx(1.0)
    reversed_counts = make_events(
        np.concatenate([k * 100_000 + 1 + np.arange(n) for k, n in enumerate(per_interval[::-1])]),
        np.zeros(t.size),
        np.zeros(t.size),
        np.ones(t.size),
    )
    seq.events = reversed_counts
    assert _events_pan_speed_correlation(seq) < 0.0


@pytest.mark.parametrize("index", [True, False, 1.0, 2.0, -1, 3, "1", np.int64(5), None])
def test_load_unlabelled_vtest_drone_accepts_only_the_integers_0_1_2(index):
    with pytest.raises(ValueError, match=r"index must be the integer 0, 1 or 2 .*got " + repr_pattern(index)):
        vtest_drone.load_unlabelled_vtest_drone(index, video="/nonexistent/vtest.avi")


def repr_pattern(value):
    import re

    return re.escape(repr(value))


@pytest.mark.parametrize("index", [2, np.int64(2), np.uint8(2)])
def test_load_unlabelled_vtest_drone_takes_python_and_numpy_integers(index, monkeypatch, vtest_path):
    seen = []
    monkeypatch.setattr(vtest_drone, "load_or_build", lambda name, params, build, **kw: seen.append(params) or "seq")
    assert vtest_drone.load_unlabelled_vtest_drone(index, video=vtest_path) == "seq"
    assert seen[0]["frame_range"] == [530, 795] and seen[0]["seed"] == 2


def test_the_tuning_split_flies_other_trajectories_under_other_names(monkeypatch, vtest_path):
    seen = []
    monkeypatch.setattr(vtest_drone, "load_or_build", lambda name, params, build, **kw: seen.append((name, params)))
    vtest_drone.load_unlabelled_vtest_drone(1, video=vtest_path, trajectory_seed=101)
    vtest_drone.load_unlabelled_vtest_drone(1, video=vtest_path, trajectory_seed=1)  # the benchmark's own
    vtest_drone.load_unlabelled_vtest_drone(1, video=vtest_path)
    (tune_name, tune), (own_name, own), (name, default) = seen
    assert tune_name == "vtest-drone-1-t101" and tune["seed"] == 101 and tune["frame_range"] == [265, 530]
    assert own_name == name == "vtest-drone-1" and own == default and default["seed"] == 1
    with pytest.raises(ValueError, match="trajectory_seed must be None or an integer >= 0"):
        vtest_drone.load_unlabelled_vtest_drone(1, video=vtest_path, trajectory_seed=-3)


def test_the_tuning_split_config_names_three_other_trajectories():
    from hydra import compose, initialize_config_dir

    from snn_cl.app import CONFIG_DIR

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        tune = compose(config_name="config", overrides=["data=vtest_drone_tune"]).data
        reported = compose(config_name="config").data
    assert reported.trajectory_seeds is None  # the benchmark's 0, 1, 2
    assert list(tune.trajectory_seeds) == [100, 101, 102] and not set(tune.trajectory_seeds) & {0, 1, 2}
    assert [list(f) for f in tune.folds] == [list(f) for f in reported.folds]


def test_pipeline_load_vtest_drone_returns_the_sequence_with_its_cached_oracle_boxes(tmp_path, monkeypatch, vtest_path):
    monkeypatch.setattr(vtest_drone, "VTEST_DRONE_SPLITS", ((0, 3), (3, 6), (6, 9)))
    builds = []
    real = vtest_drone.build_vtest_drone_sequence
    monkeypatch.setattr(vtest_drone, "build_vtest_drone_sequence", lambda *a, **k: builds.append(a[0]) or real(*a, **k))
    params = SMALL.replace(upsample_factor=4)
    oracle = FixedBoxOracle()
    seq = load_vtest_drone(2, tmp_path, params, progress=False, video=vtest_path, oracle=oracle)
    assert builds == [(6, 9)] and oracle.calls == 3
    # frame pixels -> sensor pixels: the scale 173 / w, 130 / h of the RGB frames
    fh, fw = seq.frames.shape[1:3]
    x1, y1, x2, y2, score = FRAME_BOX
    expected = [x1 * 173 / fw, y1 * 130 / fh, x2 * 173 / fw, y2 * 130 / fh, score]
    for boxes in seq.oracle_boxes:
        np.testing.assert_allclose(boxes, [expected])
    assert seq.boxes is None  # no exact boxes for a real video
    assert seq.metadata["oracle"]["identity"]["oracle"] == "fixed-box"
    assert [p.name for p in (tmp_path / "labels").iterdir()] == [
        f"vtest-drone-2-{seq.metadata['oracle']['cache_key'][:16]}.npz"
    ]
    again_oracle = FixedBoxOracle()
    again = load_vtest_drone(2, tmp_path, params, progress=False, video=vtest_path, oracle=again_oracle)
    assert builds == [(6, 9)] and again_oracle.calls == 0  # neither built nor labelled again
    assert again == seq
    unlabelled = load_vtest_drone(2, tmp_path, params, progress=False, video=vtest_path, oracle=None)
    assert unlabelled.oracle_boxes is None and builds == [(6, 9)]


def test_version_2_defaults_to_the_davis346_emulator_and_keys_the_cache_on_it(vtest_path, monkeypatch):
    from snn_cl.data.sequence import content_hash

    assert VtestDroneParams().emulator == EmulatorParams.davis346()
    textbook = VtestDroneParams(emulator=EmulatorParams())
    assert textbook.emulator.c_pos == 0.2 and textbook.emulator.log_eps == 0.02

    def key(params):
        return content_hash(vtest_drone._build_params((0, 265), 0, params, vtest_path))

    default = key(VtestDroneParams())
    assert key(textbook) != default
    assert key(VtestDroneParams(emulator=EmulatorParams.davis346(c_sigma=0.0))) != default
    assert vtest_drone._build_params((0, 265), 0, VtestDroneParams(), vtest_path)["opencv_version"] == cv2.__version__
    monkeypatch.setattr(cv2, "__version__", "4.99.0")
    assert key(VtestDroneParams()) != default
