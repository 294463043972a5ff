"""The vtest-drone benchmark (docs/data.md): a virtual drone camera flying over ``vtest.avi``.

OpenCV's sample clip ``vtest.avi`` (768×576, 10 fps, 795 frames, people walking, seen from
above) is watched by a virtual DAVIS346: a smooth, seeded, zooming and panning crop window
(:func:`snn_cl.data.trajectory.smooth_crop_trajectory`) rendered at 346×260.  The source video
is upsampled 20× by optical-flow interpolation (:func:`snn_cl.events.flow.upsample_frames`,
DIS flow), each interpolated source frame at time ``t`` is cropped with the window at time
``t`` (the camera moves continuously) and fed to the DVS emulator
(:class:`snn_cl.events.emulator.DVSEmulator`), which gives events at a 200 fps equivalent
(dt = 5 ms).  For each *original* frame the crop window is cut from the native 768×576 RGB
frame and resized to one fixed size per sequence (the window's mean native size), so the
oracle detector sees the people at the source's resolution: at 346×260 SSDLite misses about
half of them (docs/labels.md).

Three sequences, source frames 0–264, 265–529 and 530–794 with trajectory seeds 0, 1, 2,
mirror the paper's three f-wall acquisitions (folds: learn 0 → test 1, 1 → 2, 2 → 0).

Version 2 (``CODE_VERSION`` ``snn_cl.data-2``): the emulator defaults to
:meth:`EmulatorParams.davis346` (thresholds fitted to a real DAVIS346).

This module builds and caches the sequences without labels (:func:`load_unlabelled_vtest_drone`):
``snn_cl.data`` sits below ``snn_cl.labels``.  The benchmark as the paper uses it, each sequence with
the oracle's boxes (``oracle_boxes``, the on-line labels, sec. ``wherethresh``), is
:func:`snn_cl.pipeline.load_vtest_drone` / :func:`snn_cl.pipeline.build_vtest_drone`; the command
line is ``snn-cl build-vtest-drone`` (:mod:`snn_cl.cli.vtest_drone`).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from snn_cl._optional import require
from snn_cl.assets import file_sha256
from snn_cl.events.emulator import DVSEmulator, EmulatorParams
from snn_cl.events.types import SensorSize, empty_events, time_index

from .sequence import Sequence, load_or_build
from .trajectory import crop_window, smooth_crop_trajectory

cv2 = require("cv2", "snn_cl.data.vtest_drone")

__all__ = [
    "VTEST_DRONE_SPLITS",
    "VTEST_DRONE_SEEDS",
    "VtestDroneParams",
    "build_vtest_drone_sequence",
    "load_unlabelled_vtest_drone",
    "vtest_drone_figures",
    "bins_set_fraction",
]

#: Source frame ranges ``[start, stop)`` of the three sequences.
VTEST_DRONE_SPLITS = ((0, 265), (265, 530), (530, 795))
#: Trajectory seed of each sequence.
VTEST_DRONE_SEEDS = (0, 1, 2)
SOURCE_SIZE = (768, 576)


@dataclass(frozen=True)
class VtestDroneParams:
    """Build parameters of a vtest-drone sequence (all enter the content hash).

    Attributes:
        sensor_width, sensor_height: the virtual sensor (DAVIS346: 346×260).
        pan_speed_px_s: median speed of the crop-window centre, **source** pixels per second
            (the prototype's 17 px/s; ≈ 11 sensor px/s at the mean zoom).
        zoom_range: ``(z_min, z_max)``, zoom 1 = the widest window of the sensor's aspect ratio
            (766×576 source px); the prototype's 1.1–1.8.
        speed_modulation: relative amplitude of the slow pan-speed variation (see
            :func:`~snn_cl.data.trajectory.smooth_crop_trajectory`).
        upsample_factor: interpolated steps per 100 ms source interval; 20 → 200 fps, dt 5 ms.
        interpolation: ``"dis"`` (optical flow, the default) or ``"linear"`` (cross-fade).
        flow_preset: DIS preset (``"ultrafast"``, ``"fast"``, ``"medium"``).  ``"fast"``: on
            frames 300–329 it gave a 1.15× frame-rate rhythm against 1.14× for ``"medium"``
            (1.19× ``"ultrafast"``) at 0.56× the build time (docs/data.md).
        flow_region: ``"window"`` interpolates each 100 ms interval only on the region the crop
            window sweeps in it (plus ``flow_margin_px``), ``"full"`` on the whole 768×576 frame.
        flow_margin_px: margin of that region, source pixels (DIS is less exact near borders).
        antialias: low-pass the source before shrinking it into the sensor view.
        rgb_size: ``(width, height)`` of the oracle frames, or ``None`` for the mean native
            window size of the sequence (aspect ratio of the sensor).
        emulator: :class:`~snn_cl.events.emulator.EmulatorParams`; default
            :meth:`EmulatorParams.davis346() <snn_cl.events.emulator.EmulatorParams.davis346>`, the
            thresholds fitted to a real DAVIS346 (``EmulatorParams()`` gives the textbook defaults).
    """

    sensor_width: int = 346
    sensor_height: int = 260
    pan_speed_px_s: float = 17.0
    zoom_range: tuple = (1.1, 1.8)
    speed_modulation: float = 0.5
    upsample_factor: int = 20
    interpolation: str = "dis"
    flow_preset: str = "fast"
    flow_region: str = "window"
    flow_margin_px: int = 32
    antialias: bool = True
    rgb_size: tuple | None = None
    emulator: EmulatorParams = field(default_factory=EmulatorParams.davis346)

    def __post_init__(self):
        if not isinstance(self.emulator, EmulatorParams):
            raise ValueError(f"VtestDroneParams.emulator must be an EmulatorParams, got {type(self.emulator).__name__}")
        for name in ("sensor_width", "sensor_height", "upsample_factor"):
            value = getattr(self, name)
            if not (isinstance(value, (int, np.integer)) and value >= 1):
                raise ValueError(f"VtestDroneParams.{name} must be an integer >= 1, got {value!r}")
        if self.flow_region not in ("window", "full"):
            raise ValueError(f"VtestDroneParams.flow_region must be 'window' or 'full', got {self.flow_region!r}")
        if not (isinstance(self.flow_margin_px, (int, np.integer)) and self.flow_margin_px >= 0):
            raise ValueError(f"VtestDroneParams.flow_margin_px must be an integer >= 0, got {self.flow_margin_px!r}")
        if self.interpolation not in ("dis", "linear"):
            raise ValueError(f"VtestDroneParams.interpolation must be 'dis' or 'linear', got {self.interpolation!r}")
        if self.rgb_size is not None and (len(self.rgb_size) != 2 or min(self.rgb_size) < 1):
            raise ValueError(f"VtestDroneParams.rgb_size must be None or (width, height), got {self.rgb_size!r}")

    @property
    def sensor_size(self) -> SensorSize:
        return SensorSize(self.sensor_width, self.sensor_height)

    def replace(self, **changes) -> "VtestDroneParams":
        return dataclasses.replace(self, **changes)


def _vtest_path(video=None) -> Path:
    if video is not None:
        path = Path(video)
    else:
        from snn_cl.assets import asset_path

        path = Path(asset_path("vtest.avi"))
    if not path.is_file():
        raise FileNotFoundError(f"{path}: vtest.avi not found")
    return path


def _read_source_frames(path: Path, start: int, stop: int):
    """Yield BGR frames ``start .. stop-1`` of the video (sequential decode, exact frame index)."""
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise ValueError(f"{path}: OpenCV cannot open the video")
    try:
        index = 0
        while index < stop:
            ok, frame = capture.read()
            if not ok:
                raise ValueError(f"{path}: the video ended at frame {index}, frames {start}..{stop - 1} were asked for")
            if index >= start:
                yield frame
            index += 1
    finally:
        capture.release()


def _mean_window_size(trajectory, times_s, sensor: SensorSize) -> tuple[int, int]:
    w = float(np.mean(trajectory.window_at(times_s)[:, 2]))
    width = int(round(w))
    return width, int(round(width * sensor.height / sensor.width))


def _upsampled_source(grey_frames, frame_times, trajectory, params, flow_options):
    """Yield ``(frame, t_us, (x, y))``: upsampled source frames (or regions of them at offset ``(x, y)``).

    ``flow_region="full"`` interpolates whole source frames in one stream.  ``"window"`` (the
    default) interpolates each source interval on the region the crop window sweeps during it,
    plus a margin, so optical flow runs on ~half the pixels; the source frames themselves are
    yielded once each.
    """
    from snn_cl.events.flow import upsample_frames

    factor = params.upsample_factor
    if params.flow_region == "full":
        for frame, t_us in upsample_frames(
            grey_frames, frame_times, factor=factor, method=params.interpolation, **flow_options
        ):
            yield frame, t_us, (0, 0)
        return
    margin = params.flow_margin_px
    previous = None
    for k, frame in enumerate(grey_frames):
        if previous is None:
            yield frame, int(frame_times[0]), (0, 0)  # the first frame only sets the emulator's references
            previous = frame
            continue
        t0, t1 = int(frame_times[k - 1]), int(frame_times[k])
        windows = trajectory.window_at(np.linspace(t0, t1, factor + 1) * 1e-6)
        height, width = frame.shape[:2]
        x0 = max(int(np.floor(windows[:, 0].min())) - margin, 0)
        y0 = max(int(np.floor(windows[:, 1].min())) - margin, 0)
        x1 = min(int(np.ceil((windows[:, 0] + windows[:, 2]).max())) + margin, width)
        y1 = min(int(np.ceil((windows[:, 1] + windows[:, 3]).max())) + margin, height)
        pair = (np.ascontiguousarray(previous[y0:y1, x0:x1]), np.ascontiguousarray(frame[y0:y1, x0:x1]))
        stream = upsample_frames(pair, (t0, t1), factor=factor, method=params.interpolation, **flow_options)
        next(stream)  # the interval's first frame was yielded by the previous interval
        for region, t_us in stream:
            yield region, t_us, (x0, y0)
        previous = frame


def build_vtest_drone_sequence(
    frame_range=(0, 265),
    seed: int = 0,
    params: VtestDroneParams | None = None,
    video=None,
    progress: bool = True,
    name: str | None = None,
) -> Sequence:
    """Build one vtest-drone sequence (no cache; see :func:`build_vtest_drone`).

    Args:
        frame_range: ``(start, stop)`` source frames, half-open.
        seed: trajectory seed.
        params: :class:`VtestDroneParams` (defaults: 346×260, 17 px/s, zoom 1.1–1.8, DIS 20×).
        video: path of ``vtest.avi``; default ``snn_cl.assets.asset_path("vtest.avi")``.
        progress: show a tqdm bar over the emulated frames.
    """
    from tqdm.auto import tqdm

    params = VtestDroneParams() if params is None else params
    start, stop = (int(v) for v in frame_range)
    if not (0 <= start and stop - start >= 2):
        raise ValueError(
            f"frame_range must be (start, stop) with 0 <= start and at least 2 frames, got {frame_range!r}"
        )
    path = _vtest_path(video)
    capture = cv2.VideoCapture(str(path))
    fps = capture.get(cv2.CAP_PROP_FPS) or 10.0
    n_total = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
    capture.release()
    if n_total and stop > n_total:
        raise ValueError(f"{path}: frame_range {frame_range!r} runs past the video's {n_total} frames")
    t_build = time.perf_counter()
    sensor = params.sensor_size
    n = stop - start
    frame_period_us = int(round(1e6 / fps))
    frame_times = np.arange(n, dtype=np.int64) * frame_period_us
    duration_s = float(frame_times[-1]) * 1e-6
    trajectory = smooth_crop_trajectory(
        duration_s,
        SOURCE_SIZE,
        (sensor.width, sensor.height),
        pan_speed_px_s=params.pan_speed_px_s,
        zoom_range=params.zoom_range,
        speed_modulation=params.speed_modulation,
        seed=seed,
    )
    frame_windows = trajectory.window_at(frame_times * 1e-6)
    rgb_size = (
        tuple(params.rgb_size)
        if params.rgb_size is not None
        else _mean_window_size(trajectory, frame_times * 1e-6, sensor)
    )
    rgb_frames = np.empty((n, rgb_size[1], rgb_size[0], 3), dtype=np.uint8)

    def grey_source():
        # the oracle's RGB crop of each original frame is cut as the frame streams past
        for k, bgr in enumerate(_read_source_frames(path, start, stop)):
            rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            rgb_frames[k] = crop_window(rgb, frame_windows[k], rgb_size, antialias=params.antialias)
            yield cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)

    emulator = DVSEmulator(sensor.height, sensor.width, params.emulator)
    chunks = []
    total = (n - 1) * params.upsample_factor + 1
    bar = tqdm(total=total, disable=not progress, desc=name or f"vtest-drone {start}-{stop - 1}", unit="frame")
    flow_options = {"preset": params.flow_preset} if params.interpolation == "dis" else {}
    for frame, t_us, offset in _upsampled_source(grey_source(), frame_times, trajectory, params, flow_options):
        window = trajectory.window_at(t_us * 1e-6)
        window[:2] -= offset  # the frame is a region of the source starting at offset
        view = crop_window(
            frame, window, (sensor.width, sensor.height), antialias=params.antialias, to_float=1.0 / 255.0
        )
        np.clip(view, 0.0, 1.0, out=view)  # bilinear/Gaussian rounding may overshoot 1 by an ulp
        chunk = emulator.feed(view, int(t_us))
        if chunk.size:
            chunks.append(chunk)
        bar.update(1)
    bar.close()
    events = np.concatenate(chunks) if chunks else empty_events(0)
    if events.size and np.any(np.diff(events["t"]) < 0):
        events = np.sort(events, order="t", kind="stable")
    build_time = time.perf_counter() - t_build
    metadata = {
        "source": "vtest.avi",
        "builder": "vtest_drone",
        "source_frames": [start, stop],
        "source_fps": fps,
        "seed": int(seed),
        "params": dataclasses.asdict(params),
        "emulator_params": dataclasses.asdict(params.emulator),
        "trajectory": trajectory.summary(),
        "frame_windows_source_px": frame_windows,
        "rgb_size": list(rgb_size),
        "build_time_s": build_time,
        "notes": "frame_windows_source_px: crop window (x0, y0, w, h) of each RGB frame in the "
        "768x576 source; frames are that window resized to rgb_size",
    }
    # frame_to_sensor: Sequence's default, the scale sensor / rgb_size
    return Sequence(
        events, sensor, rgb_frames, frame_times, None, None, metadata, name or f"vtest-drone-{start:03d}-{stop - 1:03d}"
    )


def _build_params(frame_range, seed, params: VtestDroneParams, video_path: Path) -> dict:
    return {
        "builder": "vtest_drone",
        "source_sha256": file_sha256(video_path),
        "frame_range": list(frame_range),
        "seed": int(seed),
        "params": dataclasses.asdict(params),  # the emulator's parameters included
        # DIS flow, resizing and decoding are OpenCV's: another version may give other events
        "opencv_version": cv2.__version__,
    }


def _check_index(index) -> int:
    if isinstance(index, (bool, np.bool_)) or not isinstance(index, (int, np.integer)) or int(index) not in (0, 1, 2):
        raise ValueError(f"index must be the integer 0, 1 or 2 (the three vtest-drone sequences), got {index!r}")
    return int(index)


def load_unlabelled_vtest_drone(
    index: int,
    cache_dir=None,
    params: VtestDroneParams | None = None,
    progress: bool = True,
    rebuild: bool = False,
    video=None,
    trajectory_seed: int | None = None,
) -> Sequence:
    """Sequence ``index`` (0, 1, 2) of the benchmark, from the cache or built and cached, without
    oracle boxes (:func:`snn_cl.pipeline.load_vtest_drone` adds them).

    Args:
        index: 0, 1 or 2 (an ``int`` or numpy integer).
        cache_dir: sequence cache (default :func:`snn_cl.data.default_cache_dir`).
        params: :class:`VtestDroneParams`.
        progress: a tqdm bar for the build.
        rebuild: rebuild the events even when an identical build is cached.
        video: path of ``vtest.avi``.
        trajectory_seed: the drone's trajectory seed; ``None`` for the benchmark's
            (:data:`VTEST_DRONE_SEEDS`).  Other seeds fly other trajectories over the same source
            frames: the tuning split (``data=vtest_drone_tune``) uses them, so that defaults are
            chosen on sequences the reported folds never see (docs/data.md).  Such a sequence is
            named ``vtest-drone-<index>-t<seed>``.

    The cache key is the sha256 of the build parameters (emulator parameters included), the source
    file's sha256, ``cv2.__version__`` and :data:`snn_cl.data.CODE_VERSION`.
    """
    index = _check_index(index)
    params = VtestDroneParams() if params is None else params
    frame_range, seed = VTEST_DRONE_SPLITS[index], VTEST_DRONE_SEEDS[index]
    name = f"vtest-drone-{index}"
    if trajectory_seed is not None:
        if (
            isinstance(trajectory_seed, (bool, np.bool_))
            or not isinstance(trajectory_seed, (int, np.integer))
            or trajectory_seed < 0
        ):
            raise ValueError(f"trajectory_seed must be None or an integer >= 0, got {trajectory_seed!r}")
        if int(trajectory_seed) != seed:
            seed = int(trajectory_seed)
            name = f"vtest-drone-{index}-t{seed}"
    path = _vtest_path(video)
    build_params = _build_params(frame_range, seed, params, path)
    return load_or_build(
        name,
        build_params,
        lambda: build_vtest_drone_sequence(frame_range, seed, params, path, progress, name=name),
        cache_dir=cache_dir,
        rebuild=rebuild,
    )


# ---------------------------------------------------------------------------------------- figures
def bins_set_fraction(
    events: np.ndarray, sensor_size, dt_us: int = 5000, downsample: int = 2, steps_per_chunk: int = 400
) -> np.ndarray:
    """Fraction of the ``2 × H × W`` input bins set in each ``dt_us`` step, after halving.

    Uses :func:`snn_cl.events.binning.bin_events` in chunks of steps (bounded memory); the
    figure the prototype measured (~3 % per 5 ms step at 173×130 on the prototype).
    """
    from snn_cl.events.binning import bin_events, downsample_events

    if events.size == 0:
        return np.zeros(0)
    small, small_sensor = downsample_events(events, sensor_size, downsample)
    t0 = int(small["t"][0])
    n_steps = (int(small["t"][-1]) - t0) // dt_us + 1
    fractions = []
    for first in range(0, n_steps, steps_per_chunk):
        k = min(steps_per_chunk, n_steps - first)
        lo, hi = time_index(small, [t0 + first * dt_us, t0 + (first + k) * dt_us])
        spikes = bin_events(small[lo:hi], small_sensor, dt_us, t_start=t0 + first * dt_us, n_steps=k)
        fractions.append(spikes.flatten(1).float().mean(1).numpy())
    return np.concatenate(fractions)


def vtest_drone_figures(sequence: Sequence) -> dict:
    """Event count, events/s, bins set per 5 ms step (at half resolution), frame rhythm, trajectory."""
    from snn_cl.events.flow import frame_rhythm_ratio

    fraction = bins_set_fraction(sequence.events, sequence.sensor_size)
    out = {
        "name": sequence.name,
        "events": int(sequence.events.size),
        "on_fraction": float(sequence.events["p"].mean()) if sequence.events.size else 0.0,
        "duration_s": sequence.duration_us * 1e-6,
        "events_per_s": sequence.events_per_second,
        "bins_set_mean": float(fraction.mean()) if fraction.size else 0.0,
        "bins_set_p10": float(np.percentile(fraction, 10)) if fraction.size else 0.0,
        "bins_set_p90": float(np.percentile(fraction, 90)) if fraction.size else 0.0,
        "frame_rhythm_ratio": frame_rhythm_ratio(sequence.events, sequence.frame_times)
        if sequence.events.size
        else float("nan"),
        "rgb_frame_size": list(sequence.frames.shape[1:3][::-1]) if sequence.frames is not None else None,
        "build_time_s": sequence.metadata.get("build_time_s"),
    }
    if sequence.oracle_boxes is not None:
        people = np.array([len(b) for b in sequence.oracle_boxes])
        out.update(
            people_per_frame_mean=float(people.mean()),
            people_per_frame_min=int(people.min()),
            people_per_frame_max=int(people.max()),
            oracle=sequence.metadata["oracle"]["identity"]["oracle"],
            oracle_ms_per_frame=sequence.metadata["oracle"]["ms_per_frame"],
        )
    out["events_pan_speed_corr"] = _events_pan_speed_correlation(sequence)
    out.update({f"trajectory_{k}": v for k, v in sequence.metadata.get("trajectory", {}).items()})
    return out


def _events_pan_speed_correlation(sequence: Sequence) -> float:
    """Pearson correlation, over source intervals, of the event count with the window-centre
    speed in sensor px/s (the prototype: background events track pan speed, correlation 0.90)."""
    windows = np.asarray(sequence.metadata.get("frame_windows_source_px", []), dtype=np.float64)
    if windows.shape[0] < 3 or sequence.events.size == 0:
        return float("nan")
    centre = windows[:, :2] + windows[:, 2:] / 2
    view_scale = sequence.sensor_size.width / (0.5 * (windows[1:, 2] + windows[:-1, 2]))
    dt_s = np.diff(sequence.frame_times) * 1e-6
    speed = np.hypot(*np.diff(centre, axis=0).T) * view_scale / dt_s
    counts = np.histogram(sequence.events["t"], bins=sequence.frame_times)[0]
    if speed.std() == 0 or counts.std() == 0:
        return float("nan")
    return float(np.corrcoef(counts, speed)[0, 1])
