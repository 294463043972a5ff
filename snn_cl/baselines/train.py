"""Offline training and testing of the CNN baselines (the paper's contrast to the one-pass learner, sec. ``expres``).

The SNN sees its learning sequence once, in order.  The CNN is the conventional alternative: trained
offline on the *same* learning sequence's frames and oracle boxes, every epoch in a new random order,
for a fixed schedule (no early stopping: the test sequence is never looked at), then tested on the
test sequence's frames with the same scorer.  The offline training set may also be another data
set than the one tested on (the protocol's ``train_keys``: a CNN trained elsewhere meeting a new scene
or sensor).

:func:`finetune_online` is the peer a practitioner would deploy beside the on-the-fly learner: the
offline CNN fine-tuned on line over a learning sequence, its frames in time order, once, with the
oracle's boxes, at a fixed budget of gradient steps per second of the stream (``finetune_steps_per_s``:
the same real-time budget as the SNN's learning when set from ``benchmarks/bench_finetune_budget.py``).

Schedule (:class:`BaselineConfig`): Adam (lr 2e-3, weight decay 1e-4) with a cosine decay to 0
over ``epochs`` x batches, batches of 16, horizontal flips with probability 1/2 (people walk both
ways; the street is not mirror-symmetric, but nothing here depends on its handedness), the seed
drawing the initial weights, the order and the flips.  Training checkpoints after every epoch
(atomically) and resumes from the last one, bit for bit.  A tqdm bar shows the epochs; a
TensorBoard writer, when given, gets the loss terms per batch.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from snn_cl._validation import Interval, Options, constrained, field_constraints, validate_fields

from .centernet import centernet_loss, centernet_targets, decode
from .frames import MODALITIES, FrameSet, Normaliser
from .squeezenet import SqueezeCenterNet, squeeze_centernet

log = logging.getLogger(__name__)

__all__ = [
    "BaselineConfig",
    "BASELINE_CONSTRAINTS",
    "TrainedBaseline",
    "train_baseline",
    "finetune_online",
    "load_baseline",
    "save_baseline",
    "predict_boxes",
    "score_filled_maps",
]

_FLAG = Options((True, False))


@dataclass
class BaselineConfig:
    """The CNN baseline's settings (the ``baseline`` config group: each field names its config key
    and its constraint, :func:`snn_cl._validation.constrained`)."""

    # rgb: frames warped to the SNN's input size; dvs: per-polarity event counts, two channels
    modality: str = constrained("rgb", Options(MODALITIES), config="baseline.modality")
    # a fixed schedule, every epoch shuffled; no early stopping
    epochs: int = constrained(30, Interval(int, 1, None), config="baseline.epochs")
    batch_size: int = constrained(16, Interval(int, 1, None), config="baseline.batch_size")
    # Adam, cosine decay to 0
    lr: float = constrained(2e-3, Interval(float, 0, None, closed="neither"), config="baseline.lr")
    weight_decay: float = constrained(1e-4, Interval(float, 0, None), config="baseline.weight_decay")
    # horizontal flips, probability 1/2
    flip: bool = constrained(True, _FLAG, config="baseline.flip")
    # boxes decoded per frame (heatmap peaks); those below min_score are dropped, each kept box is
    # filled with its score
    top_k: int = constrained(20, Interval(int, 1, None), config="baseline.top_k")
    min_score: float = constrained(0.01, Interval(float, 0, 1), config="baseline.min_score")
    seed: int = constrained(0, Interval(int, 0, None))
    # on-line fine-tuning after the offline training (finetune_online): one unshuffled pass over a
    # learning sequence, each step on the newest finetune_window frames, constant-lr Adam, a budget of
    # finetune_steps_per_s gradient steps per stream second (baseline=cnn_*_finetune sets finetune)
    finetune: bool = constrained(False, _FLAG, config="baseline.finetune")
    finetune_lr: float = constrained(2e-4, Interval(float, 0, None, closed="neither"), config="baseline.finetune_lr")
    finetune_steps_per_s: float = constrained(
        20.0, Interval(float, 0, None, closed="neither"), config="baseline.finetune_steps_per_s"
    )
    finetune_window: int = constrained(8, Interval(int, 1, None), config="baseline.finetune_window")

    def __post_init__(self):
        validate_fields(self)

    def to_dict(self) -> dict:
        return asdict(self)


#: every BaselineConfig field -> its constraint (read off the fields)
BASELINE_CONSTRAINTS = field_constraints(BaselineConfig)


@dataclass
class TrainedBaseline:
    """A trained CNN with the normalisation of its training frames and its loss history."""

    model: SqueezeCenterNet
    normaliser: Normaliser
    config: BaselineConfig
    history: dict
    wall_s: float = 0.0


def _targets(frames: FrameSet, out_size, stride: int, flipped: bool) -> dict[str, torch.Tensor]:
    H, W = frames.size
    stacks = {"heatmap": [], "size": [], "offset": [], "mask": []}
    for boxes in frames.boxes:
        b = np.asarray(boxes, np.float64).reshape(-1, 4)
        if flipped:
            b = np.stack([W - b[:, 2], b[:, 1], W - b[:, 0], b[:, 3]], axis=1)
        for key, value in centernet_targets(b, out_size, stride).items():
            stacks[key].append(value)
    return {k: torch.from_numpy(np.stack(v)) for k, v in stacks.items()}


def _train_step(model, optimiser, images, targets, idx, flip, use_flip: bool) -> dict:
    """One gradient step on the frames ``idx`` (``flip``: which of them are mirrored); the losses."""
    x = images[idx].clone()
    x[flip] = x[flip].flip(-1)
    t = {
        k: torch.where(flip.view(-1, *([1] * (v.dim() - 1))), targets[1][k][idx], v[idx]) if use_flip else v[idx]
        for k, v in targets[0].items()
    }
    losses = centernet_loss(model(x), t["heatmap"], t["size"], t["offset"], t["mask"])
    optimiser.zero_grad(set_to_none=True)
    losses["total"].backward()
    optimiser.step()
    return losses


def _checkpoint_state(model, optimiser, scheduler, generator, epoch, history, normaliser, config, wall_s) -> dict:
    return {
        "model": model.state_dict(),
        "optimiser": optimiser.state_dict(),
        "scheduler": scheduler.state_dict(),
        "generator": generator.get_state(),
        "epoch": epoch,
        "history": history,
        "normaliser": normaliser.to_dict(),
        "config": config.to_dict(),
        "wall_s": wall_s,
    }


def train_baseline(
    frames: FrameSet,
    config: BaselineConfig | None = None,
    *,
    checkpoint: str | Path | None = None,
    progress: bool = True,
    writer=None,
    max_epochs: int | None = None,
    checkpoint_extra: dict | None = None,
) -> TrainedBaseline:
    """Train a :func:`~snn_cl.baselines.squeeze_centernet` on ``frames`` (one learning sequence).

    ``checkpoint``: a file written after every epoch and resumed from when it exists (its config
    must match; a different one is refused rather than mixed; a damaged one is set aside with a
    one-line notice and the training starts afresh).  The file is read without running code
    (:func:`snn_cl._stored.load_torch_state`: its header first, then ``weights_only=True``).
    ``max_epochs`` stops early after that many epochs *of this call* (to test resume; the schedule
    stays that of ``config.epochs``).  ``checkpoint_extra``: entries stored beside the state and in
    the file's header (the protocol's fingerprint).
    """
    import time

    from tqdm.auto import tqdm

    from snn_cl._atomic import atomic_path

    config = config or BaselineConfig()
    if frames.modality != config.modality:
        raise ValueError(f"train_baseline: the frames are {frames.modality!r}, the config says {config.modality!r}")
    torch.manual_seed(config.seed)
    model = squeeze_centernet(frames.images.shape[1])
    generator = torch.Generator().manual_seed(config.seed)
    normaliser = Normaliser.fit(frames.images)
    images = torch.from_numpy(normaliser(frames.images))
    out_size = model.output_size(*frames.size)
    targets = (
        _targets(frames, out_size, model.stride, False),
        _targets(frames, out_size, model.stride, True) if config.flip else None,
    )
    n = len(frames)
    batches = (n + config.batch_size - 1) // config.batch_size
    optimiser = torch.optim.Adam(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, T_max=config.epochs * batches)
    history = {"loss": [], "heatmap": [], "size": [], "offset": []}
    first_epoch, wall_before = 0, 0.0
    state = None
    if checkpoint is not None and Path(checkpoint).exists():
        from snn_cl._stored import StoredFileError, load_torch_state, read_torch_header

        try:
            stored_config = read_torch_header(checkpoint).get("config")
        except StoredFileError:
            stored_config = None  # damaged: set aside below
        if stored_config is not None and stored_config != config.to_dict():
            raise ValueError(
                f"{checkpoint}: a checkpoint of another baseline config ({stored_config}); "
                f"remove it or use another folder"
            )
        try:
            state, _ = load_torch_state(checkpoint)
            if state.get("config") != config.to_dict() or not isinstance(state.get("epoch"), int):
                raise StoredFileError(checkpoint, "not a checkpoint of this baseline config")
        except StoredFileError as exc:
            log.warning(f"train_baseline: {exc}: training from the first epoch")
            state = None
    if state is not None:
        model.load_state_dict(state["model"])
        optimiser.load_state_dict(state["optimiser"])
        scheduler.load_state_dict(state["scheduler"])
        generator.set_state(state["generator"])
        history, first_epoch, wall_before = state["history"], state["epoch"], state["wall_s"]
        normaliser = Normaliser.from_dict(state["normaliser"])
    last_epoch = config.epochs if max_epochs is None else min(config.epochs, first_epoch + max_epochs)
    t0 = time.perf_counter()
    model.train()
    bar = tqdm(
        range(first_epoch, last_epoch),
        desc=f"train cnn-{config.modality} on {frames.name}",
        unit="epoch",
        disable=not progress,
        initial=first_epoch,
        total=config.epochs,
    )
    for epoch in bar:
        order = torch.randperm(n, generator=generator)
        flips = torch.rand(n, generator=generator) < 0.5 if config.flip else torch.zeros(n, dtype=torch.bool)
        sums = {k: 0.0 for k in history}
        for b in range(batches):
            idx = order[b * config.batch_size : (b + 1) * config.batch_size]
            losses = _train_step(model, optimiser, images, targets, idx, flips[idx], config.flip)
            scheduler.step()
            for key, name in (("loss", "total"), ("heatmap", "heatmap"), ("size", "size"), ("offset", "offset")):
                sums[key] += losses[name].item()
            if writer is not None:
                step = epoch * batches + b
                for name, value in losses.items():
                    writer.add_scalar(f"baseline/{config.modality}/{name}", value.item(), step)
        for key in history:
            history[key].append(sums[key] / batches)
        bar.set_postfix(loss=f"{history['loss'][-1]:.3f}")
        if checkpoint is not None:
            from snn_cl._stored import write_torch_state

            state = _checkpoint_state(
                model,
                optimiser,
                scheduler,
                generator,
                epoch + 1,
                history,
                normaliser,
                config,
                wall_before + time.perf_counter() - t0,
            )
            header = {**(checkpoint_extra or {}), "config": config.to_dict(), "epoch": epoch + 1, "kind": "cnn"}
            with atomic_path(checkpoint) as tmp:
                write_torch_state(tmp, {**(checkpoint_extra or {}), **state}, header)
    model.eval()
    return TrainedBaseline(model, normaliser, config, history, wall_before + time.perf_counter() - t0)


def finetune_online(
    trained: TrainedBaseline,
    frames: FrameSet,
    config: BaselineConfig | None = None,
    *,
    progress: bool = True,
    writer=None,
) -> tuple[TrainedBaseline, dict]:
    """The offline CNN ``trained`` fine-tuned on line over ``frames`` (one learning sequence's frames
    with the oracle's boxes), once, in time order: the CNN that also learns on the spot.

    At each frame, as it arrives, the CNN takes the gradient steps its budget allows, each on the
    newest ``finetune_window`` frames seen so far (the current one and those just before it; never a
    later one), mirrored with probability 1/2 (``flip``), with Adam at the constant ``finetune_lr``
    (``weight_decay`` as offline), from the offline weights and with the offline normalisation (the
    deployed model's statistics).  The budget is ``finetune_steps_per_s`` gradient steps per second of
    the stream: at each frame the CNN takes the whole steps that rate gives the stream so far (one frame
    period before the first frame to this one) less those already taken, so a stream of any frame
    rate gets the same compute per second.

    ``config``: the settings (default ``trained.config``; its ``modality`` must be the frames').
    Returns the fine-tuned copy (``trained`` is left as it was) and the pass's figures:
    ``finetune_frames``, ``finetune_steps``, ``finetune_wall_s`` (the gradient steps' wall time),
    ``finetune_stream_s`` (the stream's duration, one frame period added for the first frame),
    ``finetune_real_time_factor`` (stream over wall: > 1 keeps up with the stream) and
    ``finetune_mean_loss``.  Deterministic for a given seed; nothing is checkpointed (a pass takes
    minutes: an interrupted one is run again from the offline weights, to the same result).
    """
    import copy
    import time

    from tqdm.auto import tqdm

    config = config or trained.config
    if frames.modality != config.modality or trained.config.modality != config.modality:
        raise ValueError(
            f"finetune_online: the frames are {frames.modality!r}, the CNN {trained.config.modality!r}, "
            f"the config {config.modality!r}"
        )
    times = np.asarray(frames.frame_times, np.float64) / 1e6
    if len(frames) == 0:
        raise ValueError(f"finetune_online: {frames.name!r} has no frames to learn from")
    if np.any(np.diff(times) < 0):
        raise ValueError(f"finetune_online: the frames of {frames.name!r} are not in time order")
    model = copy.deepcopy(trained.model).train()
    torch.manual_seed(config.seed)
    generator = torch.Generator().manual_seed(config.seed)
    images = torch.from_numpy(trained.normaliser(frames.images))
    out_size = model.output_size(*frames.size)
    targets = (
        _targets(frames, out_size, model.stride, False),
        _targets(frames, out_size, model.stride, True) if config.flip else None,
    )
    optimiser = torch.optim.Adam(model.parameters(), lr=config.finetune_lr, weight_decay=config.weight_decay)
    period = float(np.median(np.diff(times))) if len(times) > 1 else 0.0
    start, steps, losses = times[0] - period, 0, []
    wall = 0.0
    for i in tqdm(range(len(frames)), desc=f"fine-tune cnn-{config.modality} on {frames.name}", unit="frame",
                  disable=not progress):  # fmt: skip
        # the steps due by this frame: the budget over the stream so far (counted from its start, not
        # summed frame by frame, so rounding never loses a step)
        n_steps = int(np.floor(config.finetune_steps_per_s * (times[i] - start) + 1e-9)) - steps
        idx = torch.arange(max(0, i - config.finetune_window + 1), i + 1)
        t0 = time.perf_counter()
        for _ in range(n_steps):
            flip = (
                torch.rand(len(idx), generator=generator) < 0.5
                if config.flip
                else torch.zeros(len(idx), dtype=torch.bool)
            )
            step_losses = _train_step(model, optimiser, images, targets, idx, flip, config.flip)
            losses.append(step_losses["total"].item())
            if writer is not None:
                for name, value in step_losses.items():
                    writer.add_scalar(f"baseline/{config.modality}/finetune_{name}", value.item(), steps)
            steps += 1
        wall += time.perf_counter() - t0
    model.eval()
    stream = float(times[-1] - times[0] + period)
    stats = {
        "finetune_frames": len(frames),
        "finetune_steps": steps,
        "finetune_wall_s": wall,
        "finetune_stream_s": stream,
        "finetune_real_time_factor": stream / wall if wall > 0 else None,
        "finetune_mean_loss": float(np.mean(losses)) if losses else None,
    }
    history = {**trained.history, "finetune_loss": losses}
    return TrainedBaseline(model, trained.normaliser, config, history, trained.wall_s), stats


def save_baseline(trained: TrainedBaseline, path, extra: dict | None = None) -> Path:
    """A trained (or fine-tuned) CNN as one file (atomically): its weights, normalisation, config and
    loss history, and ``extra`` entries (the protocol's fingerprint); :func:`load_baseline` reads it."""
    from snn_cl._atomic import atomic_path

    path = Path(path)
    with atomic_path(path) as tmp:
        torch.save(
            {
                **(extra or {}),
                "model": trained.model.state_dict(),
                "normaliser": trained.normaliser.to_dict(),
                "config": trained.config.to_dict(),
                "history": trained.history,
                "wall_s": trained.wall_s,
            },
            tmp,
        )
    return path


def load_baseline(path) -> TrainedBaseline:
    """A CNN from :func:`save_baseline`'s file or from a finished :func:`train_baseline` checkpoint
    (one that stopped before its last epoch is refused), ready for :func:`predict_boxes`.  Read with
    ``weights_only=True``: tensors and plain values only, nothing is executed."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such CNN file")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        config = BaselineConfig(**state["config"])
    except Exception as exc:  # noqa: BLE001 - any unreadable file gets the same one line
        raise ValueError(f"{path}: not a CNN baseline file ({type(exc).__name__}: {exc})") from None
    if "epoch" in state and state["epoch"] < config.epochs:
        raise ValueError(f"{path}: the training stopped after epoch {state['epoch']} of {config.epochs}")
    model = squeeze_centernet(len(state["normaliser"]["mean"]))
    model.load_state_dict(state["model"])
    return TrainedBaseline(
        model.eval(), Normaliser.from_dict(state["normaliser"]), config, state["history"], float(state["wall_s"])
    )


@torch.no_grad()
def predict_boxes(trained: TrainedBaseline, frames: FrameSet, batch_size: int = 64) -> list[np.ndarray]:
    """The CNN's boxes per frame, ``[k, 5]`` (x1, y1, x2, y2, score) in input pixels."""
    model = trained.model.eval()
    images = trained.normaliser(frames.images)
    out = []
    for a in range(0, len(frames), batch_size):
        output = model(torch.from_numpy(images[a : a + batch_size]))
        out += decode(output, model.stride, frames.size, trained.config.top_k, trained.config.min_score)
    return out


def score_filled_maps(boxes_per_frame: list, size: tuple[int, int]) -> np.ndarray:
    """``[F, H, W]`` attention maps: each box filled with its score, the maximum where boxes overlap
    (:func:`snn_cl.eval.box_attention_map` with ``fill="score"``), so a d_th sweep traces a curve."""
    from snn_cl.eval.metrics import box_attention_map

    maps = np.zeros((len(boxes_per_frame), *size), np.float32)
    for i, boxes in enumerate(boxes_per_frame):
        maps[i] = box_attention_map(boxes, size, fill="score")
    return maps
