"""Learn once over a sequence, then run a test sequence: the paper's continual protocol (sec. ``expres``).

:func:`learn_sequence` shows a :class:`~snn_cl.data.Sequence` to a :class:`ContinualDetector` once,
in its natural order: events are halved to the network's input, binned into dt steps, and the label
map of each RGB frame (oracle boxes, or exact boxes for synthetic data) is handed to the detector at
the first step at or after the frame's time, then held.  It is a plain step loop,
:func:`run_learning`, and observers (:mod:`snn_cl.learn.observers`): the history of losses and
rates, the progress bar with the live loss, TensorBoard, and atomic checkpoints of the whole state
(resume = an uninterrupted run, bit for bit).

:func:`test_sequence` runs a test sequence with learning off and returns, at each label time, the
attention map interpolated back to H x W, the event-density reference map (events per pixel in the
same N_s-step window, normalised by its maximum: no learning), and the boxes to score against.

Both loops call the thread policy (:func:`snn_cl.runtime.adapt_threads`) once per step;
:meth:`ContinualDetector.step` itself leaves the process's threads alone.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from snn_cl._validation import Interval, NoneOr, Options, constrained, validate_fields
from snn_cl.events.binning import bin_events, downsample_events
from snn_cl.events.types import SensorSize, time_index
from snn_cl.runtime import adapt_threads

from .detector import ContinualDetector
from .observers import Checkpoints, History, Observer, ProgressBar, TensorBoardLog
from .records import LearnRun

__all__ = [
    "InputSettings",
    "SequenceInput",
    "prepare_input",
    "LearnRun",
    "run_learning",
    "learn_sequence",
    "learn_summary",
    "test_sequence",
    "test_baseline",
    "test_frames",
    "EventWindow",
    "TestResult",
    "LearnSummary",
    "Observer",
]

CHUNK_STEPS = 200  # steps binned at once (bounded memory, exact: bins do not depend on the chunking)

_COUNT = Interval(int, 1, None)


@dataclass(frozen=True)
class InputSettings:
    """How a sequence becomes the network's input: one value for every loop and the protocol.

    Attributes:
        downsample: the sensor's pixels merged into one network pixel per side (2: DAVIS346's
            346 x 260 -> 173 x 130, :func:`snn_cl.events.downsample_events`).
        dt_us: the simulation step in microseconds (5000: the paper's 5 ms).
        label_source: the boxes learned from and scored against: ``"oracle"``
            (``sequence.oracle_boxes``), ``"ground_truth"`` (``sequence.boxes``) or ``"auto"`` (oracle
            boxes when the sequence has them, else ground truth).
        max_steps: stop each sequence after this many steps (None: the whole sequence).

    A learning run's fingerprint holds :meth:`to_dict` (:func:`snn_cl.learn.protocol.fold_fingerprints`).
    """

    downsample: int = constrained(2, _COUNT)
    dt_us: int = constrained(5000, _COUNT)
    label_source: str = constrained("auto", Options(("auto", "oracle", "ground_truth")))
    max_steps: int | None = constrained(None, NoneOr(_COUNT))

    def __post_init__(self):
        validate_fields(self)

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def dt(self) -> float:
        """The step in seconds."""
        return self.dt_us / 1e6

    def steps_of(self, n_steps: int) -> int:
        """The steps run of a sequence of ``n_steps``: all of them, or ``max_steps`` at most."""
        return n_steps if self.max_steps is None else min(n_steps, int(self.max_steps))


_INPUT_KEYWORDS = ("downsample", "dt_us", "label_source", "max_steps")


def _input_settings(where: str, inputs: InputSettings | None, loose: dict) -> InputSettings:
    """``inputs``, or an :class:`InputSettings` of the loose keywords of earlier versions (a
    ``FutureWarning``); anything else is a ``TypeError`` naming it."""
    unknown = sorted(set(loose) - set(_INPUT_KEYWORDS))
    if unknown:
        raise TypeError(f"{where}() got an unexpected keyword argument {unknown[0]!r}")
    if inputs is not None and not isinstance(inputs, InputSettings):
        raise TypeError(f"{where}: expected inputs to be a snn_cl.learn.InputSettings, got {type(inputs).__name__}")
    if not loose:
        return InputSettings() if inputs is None else inputs
    if inputs is not None:
        raise TypeError(
            f"{where}: give the input settings once, as inputs=InputSettings(...), not also {sorted(loose)}"
        )
    given = ", ".join(f"{k}={v!r}" for k, v in loose.items())
    warnings.warn(
        f"{where}({given}): the input settings are one value now, inputs=InputSettings({given}) "
        "(snn_cl.learn.InputSettings); the loose keywords will be removed",
        FutureWarning,
        stacklevel=3,
    )
    return replace(InputSettings(), **loose)


@dataclass
class SequenceInput:
    """A sequence as the network sees it: halved events, the step grid and the label schedule."""

    name: str
    events: np.ndarray
    input_size: tuple[int, int]  # (H, W)
    dt_us: int
    t_start: int
    n_steps: int
    label_steps: np.ndarray  # step index of each RGB frame's label
    frame_times: np.ndarray
    boxes: list  # per frame: [k, 4] network-input pixels (x1, y1, x2, y2)
    label_source: str  # the boxes' source ("oracle" or "ground_truth"), as resolved

    def steps(self, first: int = 0):
        """Yield ``(k, spikes [2, H, W] bool)`` for steps ``first .. n_steps - 1``."""
        H, W = self.input_size
        sensor = SensorSize(W, H)
        for c0 in range(first, self.n_steps, CHUNK_STEPS):
            k = min(CHUNK_STEPS, self.n_steps - c0)
            a = self.t_start + c0 * self.dt_us
            lo, hi = time_index(self.events, [a, a + k * self.dt_us])
            block = bin_events(self.events[lo:hi], sensor, self.dt_us, t_start=a, n_steps=k)
            for j in range(k):
                yield c0 + j, block[j]


def prepare_input(
    sequence, inputs: InputSettings | None = None, *, input_size: tuple[int, int] | None = None, **loose
) -> SequenceInput:
    """Downsample and schedule a sequence for the network, as ``inputs`` (:class:`InputSettings`) says.

    The label source ``"auto"`` is resolved (oracle boxes when present, else ground truth). Boxes are
    mapped from sensor pixels to network-input pixels by the downsampling scale.  ``input_size``:
    the ``(H, W)`` the network expects (a ``ValueError`` when the sequence gives another).
    ``inputs.max_steps`` is the loops' to apply (the whole sequence is scheduled).
    """
    inputs = _input_settings("prepare_input", inputs, loose)
    downsample, dt_us, label_source = inputs.downsample, inputs.dt_us, inputs.label_source
    if downsample > 1:
        events, sensor = downsample_events(sequence.events, sequence.sensor_size, downsample)
    else:
        events, sensor = sequence.events, sequence.sensor_size
    if input_size is not None and tuple(input_size) != (sensor.height, sensor.width):
        raise ValueError(
            f"{sequence.name}: the network expects {input_size[0]}x{input_size[1]} (H x W) input, the "
            f"sequence gives {sensor.height}x{sensor.width} after downsampling by {downsample}"
        )
    if label_source == "auto":
        label_source = "oracle" if getattr(sequence, "oracle_boxes", None) is not None else "ground_truth"
    boxes = sequence.label_boxes(label_source)
    sx = sensor.width / sequence.sensor_size.width
    sy = sensor.height / sequence.sensor_size.height
    scaled = [
        np.asarray(b, dtype=np.float64).reshape(-1, np.shape(b)[1] if np.size(b) else 4)[:, :4]
        * np.array([sx, sy, sx, sy])
        for b in boxes
    ]
    times = [int(events["t"][0])] if events.size else []
    if sequence.n_frames:
        times.append(int(sequence.frame_times[0]))
    t_start = min(times) if times else 0
    t_end = int(events["t"][-1]) + 1 if events.size else t_start
    if sequence.n_frames:
        t_end = max(t_end, int(sequence.frame_times[-1]) + 1)
    n_steps = int(math.ceil((t_end - t_start) / dt_us))
    # the label of a frame applies from the first step at or after its time
    label_steps = np.ceil((sequence.frame_times - t_start) / dt_us).astype(np.int64)
    return SequenceInput(
        sequence.name,
        events,
        (sensor.height, sensor.width),
        dt_us,
        t_start,
        n_steps,
        label_steps,
        np.asarray(sequence.frame_times),
        scaled,
        label_source,
    )


@dataclass
class LearnSummary:
    steps: int
    steps_this_run: int
    wall_s: float
    simulated_s: float
    real_time_factor: float | None
    mean_loss: float | None
    pruned_fraction: float | None
    psi_frozen_fraction: float | None
    td_spike_rate: float | None
    coding_rate: float
    phi_norm_start: float
    phi_norm_end: float
    history: dict = field(default_factory=dict)


@dataclass
class TestResult:
    """What a test run gives the evaluation: one entry per label frame of the test sequence."""

    name: str
    frame_times: np.ndarray
    attention: np.ndarray  # [F, H, W] float32, attention interpolated back to the input size
    attention_cells: np.ndarray  # [F, D_x, D_y] float32, the readout's map
    density: np.ndarray  # [F, H, W] float32, the event-density reference (no learning)
    boxes: list  # per frame [k, 4], network-input pixels
    event_frames: np.ndarray  # [F, H, W] int8: ON - OFF counts in the window (for montages)
    real_time_factor: float | None = None
    ms_per_frame: float | None = None  # CNN baselines: inference wall time per frame (not stored in test.npz)


def run_learning(
    detector: ContinualDetector,
    data: SequenceInput,
    observers=(),
    *,
    n_steps: int | None = None,
    start: int = 0,
    held: int | None = None,
    wall_before: float = 0.0,
) -> LearnRun:
    """Step ``detector`` (learning on) over ``data`` from step ``start`` to ``n_steps``, handing each
    frame's label at its step, and call the observers' hooks (:mod:`snn_cl.learn.observers`).

    The loop owns the thread policy: :func:`snn_cl.runtime.adapt_threads` runs once before every step
    (it changes only torch's thread count, which changes no result).  ``held``: the frame whose label
    the detector already holds (on resume the label itself is in the detector's state);
    ``wall_before``: the wall time the resumed parts took (so the summary counts the whole pass).
    """
    n_steps = data.n_steps if n_steps is None else n_steps
    run = LearnRun(detector, data, n_steps, start, start, held, wall_before=float(wall_before))
    label_at = {int(k): i for i, k in enumerate(data.label_steps)}
    detector.train()
    for observer in observers:
        observer.on_start(run)
    t_wall = run.started_at = time.perf_counter()
    for k, spikes in data.steps(start):
        if k >= n_steps:
            break
        frame = label_at.get(k)
        label = None
        if frame is not None:
            run.held = frame
            label = detector.label_from_boxes(data.boxes[frame])
            for observer in observers:
                observer.on_label(run, k, frame)
        adapt_threads()
        attention = detector.step(spikes, label)
        run.done = k + 1
        run.record = detector.observables()
        for observer in observers:
            observer.on_step(run, k, spikes, attention)
    run.wall_s = time.perf_counter() - t_wall
    for observer in observers:
        observer.on_end(run)
    return run


def learn_summary(run: LearnRun, history: History) -> LearnSummary:
    """A pass's :class:`LearnSummary` from its run and its history: the whole pass, resumed parts
    included (``steps``, ``simulated_s``, ``wall_s``, ``real_time_factor``), and ``steps_this_run``."""
    steps_this_run = run.done - run.start
    simulated = run.done * run.data.dt_us / 1e6
    wall = run.wall_before + run.wall_s
    return LearnSummary(
        run.done,
        steps_this_run,
        wall,
        simulated,
        simulated / wall if wall > 0 else None,
        history.mean("loss"),
        history.mean("pruned"),
        history.mean("psi_frozen"),
        history.mean("td_spikes"),
        history.mean("coding") or 0.0,
        history.phi_start,
        run.detector.observables().phi_norm,
        history.values,
    )


def learn_sequence(
    detector: ContinualDetector,
    sequence,
    inputs: InputSettings | None = None,
    *,
    progress: bool = True,
    writer=None,
    checkpoint: Path | None = None,
    checkpoint_every: int = 1000,
    log_every: int = 50,
    image_every: int = 1000,
    tag: str = "learn",
    fingerprint: str | None = None,
    observers=(),
    **loose,
) -> LearnSummary:
    """Show ``sequence`` to ``detector`` once, in order, learning on line (see module docstring).

    ``inputs`` (:class:`InputSettings`, default: its defaults) says how the sequence becomes the
    network's input and how many steps of it are learned (``inputs.max_steps``).

    Composed of :func:`run_learning` and the observers of :mod:`snn_cl.learn.observers`, in this
    order: :class:`History`, :class:`ProgressBar` (``progress``), :class:`TensorBoardLog` (with a
    ``writer``: scalars every ``log_every`` steps, figures every ``image_every``), :class:`Checkpoints`
    (with a ``checkpoint`` path), then your own ``observers``.

    With ``checkpoint`` set, the whole state is saved there atomically every ``checkpoint_every``
    steps and at the end; if the file exists the run resumes from it, unless ``fingerprint`` is
    given and the checkpoint carries another one (a run of another configuration, code or data:
    it is then ignored, with a one-line notice, and replaced).

    An observer of your own, e.g. the mean attention at each new label::

        class LabelAttention(Observer):
            def __init__(self):
                self.means, self.pending = [], False
            def on_label(self, run, k, frame):
                self.pending = True
            def on_step(self, run, k, spikes, attention):
                if self.pending:
                    self.means.append(float(attention.mean()))
                    self.pending = False

        seen = LabelAttention()
        learn_sequence(detector, sequence, observers=[seen])
    """
    inputs = _input_settings("learn_sequence", inputs, loose)
    cfg = detector.config
    data = prepare_input(sequence, inputs, input_size=(cfg.height, cfg.width))
    n_steps = inputs.steps_of(data.n_steps)
    history = History(detector)
    parts = [history, ProgressBar(progress)]
    if writer is not None:
        parts.append(TensorBoardLog(writer, history, tag, log_every=log_every, image_every=image_every))
    start, held = 0, None
    if checkpoint is not None:
        saver = Checkpoints(checkpoint, history, every=checkpoint_every, fingerprint=fingerprint, tag=tag)
        start, held = saver.resume(detector)
        wall_before = saver.wall_before
        parts.append(saver)
    else:
        wall_before = 0.0
    run = run_learning(
        detector, data, [*parts, *observers], n_steps=n_steps, start=start, held=held, wall_before=wall_before
    )
    return learn_summary(run, history)


class EventWindow:
    """The event-density reference's running count: input spikes per pixel over the last N_s steps.

    ``push(k, spikes)`` adds step ``k``'s ``[2, H, W]`` spikes and drops step ``k - N_s``'s;
    :meth:`density` is the count summed over polarities and divided by its maximum (the reference
    map, no learning); :meth:`event_frame` the ON - OFF count (int8, for montages).
    """

    def __init__(self, window_steps: int, height: int, width: int):
        self.ring = torch.zeros(window_steps, 2, height, width, dtype=torch.int16)
        self.count = torch.zeros(2, height, width, dtype=torch.int32)

    def push(self, k: int, spikes: torch.Tensor) -> None:
        s16 = spikes.to(torch.int16)
        slot = k % self.ring.shape[0]
        self.count += s16 - self.ring[slot]
        self.ring[slot] = s16

    def density(self) -> np.ndarray:
        total = self.count.sum(0).float()
        return (total / total.max().clamp_min(1)).numpy()

    def event_frame(self) -> np.ndarray:
        return (self.count[1] - self.count[0]).clamp(-127, 127).to(torch.int8).numpy()


def test_frames(data: SequenceInput, n_steps: int) -> tuple[dict, list]:
    """The label frames a test scores: ``({step: [frame, ...]}, frames in order)``, those whose label
    step falls inside the ``n_steps`` run."""
    wanted = {}
    for i, k in enumerate(data.label_steps):
        if 0 <= k < n_steps:
            wanted.setdefault(int(k), []).append(i)
    return wanted, sorted(i for v in wanted.values() for i in v)


@torch.no_grad()
def test_sequence(
    detector: ContinualDetector,
    sequence,
    inputs: InputSettings | None = None,
    *,
    progress: bool = True,
    reset: bool = True,
    **loose,
) -> TestResult:
    """Run ``sequence`` with learning off; collect attention and event-density maps at each label time.

    ``inputs``: as :func:`learn_sequence`'s (the same :class:`InputSettings` for both halves of a fold).

    The network state is reset to rest first (``reset``): the test sequence is a different
    acquisition; it then runs on :meth:`ContinualDetector.export_inference` (the same maps, without
    the learning machinery). With ``reset=False`` the detector itself continues from its state. The event-density reference is the count of input spikes per pixel over the same
    N_s-step window as the rate window, summed over polarities and divided by its maximum.
    """
    from tqdm.auto import tqdm

    inputs = _input_settings("test_sequence", inputs, loose)
    cfg = detector.config
    data = prepare_input(sequence, inputs, input_size=(cfg.height, cfg.width))
    n_steps = inputs.steps_of(data.n_steps)
    detector.eval()
    if reset:
        detector.reset_state()
        if detector.has_learning_state:
            # the learned weights in an inference-only network (no error layer, rules or TD synapse):
            # the same attention bit for bit (tested), in a fraction of the time
            detector = detector.export_inference()
    H, W = data.input_size
    window = EventWindow(cfg.window_steps, H, W)
    wanted, frames = test_frames(data, n_steps)
    slot = {i: j for j, i in enumerate(frames)}
    Dx, Dy = detector.grid
    att = np.zeros((len(frames), H, W), np.float32)
    cells = np.zeros((len(frames), Dx, Dy), np.float32)
    dens = np.zeros((len(frames), H, W), np.float32)
    evf = np.zeros((len(frames), H, W), np.int8)
    t_wall = time.perf_counter()
    for k, spikes in tqdm(data.steps(0), total=n_steps, desc=f"test {data.name}", unit="step", disable=not progress):
        if k >= n_steps:
            break
        adapt_threads()  # the loop owns the thread policy (snn_cl.runtime)
        a = detector.step(spikes, readout=k in wanted)  # the readout only where a label frame is scored
        window.push(k, spikes)
        for i in wanted.get(k, ()):
            j = slot[i]
            cells[j] = a.numpy()
            att[j] = detector.attention_to_input(a).numpy()
            dens[j] = window.density()
            evf[j] = window.event_frame()
    wall = time.perf_counter() - t_wall
    simulated = n_steps * inputs.dt_us / 1e6
    return TestResult(
        data.name,
        data.frame_times[frames],
        att,
        cells,
        dens,
        [data.boxes[i] for i in frames],
        evf,
        simulated / wall if wall > 0 else None,
    )


@torch.no_grad()
def test_baseline(
    trained,
    sequence,
    inputs: InputSettings | None = None,
    *,
    window_steps: int,
    progress: bool = True,
    **loose,
) -> TestResult:
    """A trained CNN baseline (:mod:`snn_cl.baselines`) on ``sequence``, as :func:`test_sequence` gives the SNN's.

    The same label frames, boxes and event-density reference (the same ``window_steps`` window of
    input spikes, so a CNN run and an SNN run of one test sequence share the reference); the
    attention map of a frame is the CNN's boxes on that frame, each filled with its score
    (:func:`snn_cl.baselines.score_filled_maps`).  ``attention_cells`` is empty (a CNN has no
    readout grid).  ``real_time_factor`` is the test sequence's duration over the CNN's wall time
    on its frames (preparing the frames and the reference not counted).
    """
    from tqdm.auto import tqdm

    from snn_cl.baselines import frame_set, predict_boxes, score_filled_maps

    inputs = _input_settings("test_baseline", inputs, loose)
    data = prepare_input(sequence, inputs)
    n_steps = inputs.steps_of(data.n_steps)
    H, W = data.input_size
    window = EventWindow(window_steps, H, W)
    wanted, frames = test_frames(data, n_steps)
    slot = {i: j for j, i in enumerate(frames)}
    dens = np.zeros((len(frames), H, W), np.float32)
    evf = np.zeros((len(frames), H, W), np.int8)
    for k, spikes in tqdm(
        data.steps(0), total=n_steps, desc=f"reference {data.name}", unit="step", disable=not progress
    ):
        if k >= n_steps:
            break
        window.push(k, spikes)
        for i in wanted.get(k, ()):
            dens[slot[i]] = window.density()
            evf[slot[i]] = window.event_frame()
    cnn_frames = frame_set(
        sequence, trained.config.modality, downsample=inputs.downsample, label_source=inputs.label_source
    )
    cnn_frames.images, cnn_frames.boxes = cnn_frames.images[frames], [cnn_frames.boxes[i] for i in frames]
    t_wall = time.perf_counter()
    boxes = predict_boxes(trained, cnn_frames)
    wall = time.perf_counter() - t_wall
    att = score_filled_maps(boxes, (H, W))
    simulated = n_steps * inputs.dt_us / 1e6
    return TestResult(
        data.name,
        data.frame_times[frames],
        att,
        np.zeros((len(frames), 0, 0), np.float32),
        dens,
        [data.boxes[i] for i in frames],
        evf,
        simulated / wall if wall > 0 else None,
        1e3 * wall / len(frames) if frames else None,
    )
