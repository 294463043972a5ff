"""Offline training and testing of the CNN baselines (the paper's contrast to the one-pass learner, sec. ``expres``).

The SNN sees its learning sequence once, in order.  The CNN is the conventional alternative: trained
offline on the *same* learning sequence's frames and oracle boxes, every epoch in a new random order,
for a fixed schedule (no early stopping: the test sequence is never looked at), then tested on the
test sequence's frames with the same scorer.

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
            flip = flips[idx]
            x = images[idx].clone()
            x[flip] = x[flip].flip(-1)
            t = {
                k: torch.where(flip.view(-1, *([1] * (v.dim() - 1))), targets[1][k][idx], v[idx])
                if config.flip
                else v[idx]
                for k, v in targets[0].items()
            }
            losses = centernet_loss(model(x), t["heatmap"], t["size"], t["offset"], t["mask"])
            optimiser.zero_grad(set_to_none=True)
            losses["total"].backward()
            optimiser.step()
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
