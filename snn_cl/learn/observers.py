"""What watches a learning pass: observers that :func:`snn_cl.learn.loop.run_learning` calls.

The learning loop only steps the detector; everything else a pass does is an observer with four
hooks, each given the pass's :class:`~snn_cl.learn.records.LearnRun` (detector, input, step counts,
held label, and ``run.record``: the last step's :class:`~snn_cl.learn.records.StepRecord`, the
learner's figures as :meth:`ContinualDetector.observables` gives them -- loss, spike rates, Phi).
Observers read that record, not the learner's internals:

* ``on_start(run)`` — once, before the first step (after a resume: ``run.start > 0``);
* ``on_label(run, k, frame)`` — a new label (``run.data.boxes[frame]``) is handed to the detector
  with step ``k``'s spikes (called before that step);
* ``on_step(run, k, spikes, attention)`` — after step ``k``;
* ``on_end(run)`` — once, after the last step (``run.done``, ``run.wall_s`` are final).

Observers are called in the order given, so one that reads another's record (the TensorBoard log and
the checkpoints read the :class:`History`) comes after it.  :class:`Observer` is the do-nothing base:
subclass it and override the hooks you need.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from snn_cl._atomic import atomic_path

from .records import LearnRun, StepRecord

log = logging.getLogger(__name__)

if TYPE_CHECKING:  # pragma: no cover
    from .detector import ContinualDetector

__all__ = ["Observer", "History", "ProgressBar", "TensorBoardLog", "Checkpoints"]

#: steps per phi-norm sample: once per simulated second at dt = 5 ms
PHI_NORM_EVERY = 200
#: steps between two updates of the progress bar's loss
POSTFIX_EVERY = 20


class Observer:
    """A learning pass's observer that does nothing: override the hooks you need."""

    def on_start(self, run: LearnRun) -> None:
        pass

    def on_label(self, run: LearnRun, k: int, frame: int) -> None:
        pass

    def on_step(self, run: LearnRun, k: int, spikes: torch.Tensor, attention: torch.Tensor) -> None:
        pass

    def on_end(self, run: LearnRun) -> None:
        pass


def empty_history() -> dict:
    """The per-step record of a pass, as checkpoints and :class:`~snn_cl.learn.loop.LearnSummary` keep it."""
    return {"loss": [], "pruned": [], "psi_frozen": [], "td_spikes": [], "coding": [], "steps": 0}


class History(Observer):
    """Records every step's loss, pruned flag, frozen-Psi flag (steps with a readout update), TD and
    coding spike rates, and the Phi norm once per :data:`PHI_NORM_EVERY` steps.

    ``phi_start`` is Phi's norm when the pass began (taken at construction, i.e. before any resume;
    :class:`Checkpoints` restores the first run's value).
    """

    def __init__(self, detector: ContinualDetector):
        self.values = empty_history()
        self.phi_start = detector.observables().phi_norm

    def on_step(self, run, k, spikes, attention):
        record, values = run.record, self.values
        if record.stats:
            values["loss"].append(record.loss)
            values["pruned"].append(record.pruned)
            values["psi_frozen"].append(record.psi_frozen)
        values["td_spikes"].append(record.td_rate)
        values["coding"].append(record.coding_rate)
        if k % PHI_NORM_EVERY == 0:
            values.setdefault("phi_norm", []).append(record.phi_norm)

    def mean(self, key: str) -> float | None:
        """The mean of one record over the whole pass (resumed parts included), None when empty."""
        return float(np.mean(self.values[key])) if self.values[key] else None

    def recent_mean(self, key: str, n: int) -> float:
        """The mean of one record's last ``n`` entries."""
        return float(np.mean(self.values[key][-n:]))


class ProgressBar(Observer):
    """A tqdm bar over the pass's steps, with the live loss and pruned flag."""

    def __init__(self, enabled: bool = True, desc: str | None = None):
        self.enabled, self.desc, self.bar = enabled, desc, None

    def on_start(self, run):
        from tqdm.auto import tqdm

        self.bar = tqdm(
            total=run.n_steps,
            initial=run.start,
            desc=self.desc or f"learn {run.data.name}",
            unit="step",
            disable=not self.enabled,
        )

    def on_step(self, run, k, spikes, attention):
        self.bar.update(1)
        record = run.record
        if record.stats and k % POSTFIX_EVERY == 0:
            self.bar.set_postfix(loss=f"{record.loss:.3f}", pruned=record.pruned)

    def on_end(self, run):
        self.bar.close()


def phi_stats(detector: ContinualDetector | StepRecord) -> dict:
    """Phi's Frobenius norm and eta1 * lambda_max(Phi^T Phi) (the unsupervised rule's step size), of
    a learner or of its step record (:meth:`StepRecord.phi_stats`)."""
    record = detector if isinstance(detector, StepRecord) else detector.observables()
    return record.phi_stats()


class TensorBoardLog(Observer):
    """Scalars every ``log_every`` steps (means over those steps from ``history``), the attention map
    and the Phi atoms every ``image_every`` steps, under ``tag/``."""

    def __init__(self, writer, history: History, tag: str = "learn", log_every: int = 50, image_every: int = 1000):
        self.writer, self.history, self.tag = writer, history, tag
        self.log_every, self.image_every = log_every, image_every

    def on_step(self, run, k, spikes, attention):
        if (k + 1) % self.log_every == 0:
            self._scalars(run.record, k)
        if (k + 1) % self.image_every == 0:
            self._figures(run, k, spikes, attention)

    def _scalars(self, record: StepRecord, k):
        add, tag, n, history = self.writer.add_scalar, self.tag, self.log_every, self.history
        if history.values["loss"]:
            add(f"{tag}/loss", history.recent_mean("loss", n), k)
            add(f"{tag}/pruned_fraction", history.recent_mean("pruned", n), k)
        add(f"{tag}/td_spike_rate", history.recent_mean("td_spikes", n), k)
        add(f"{tag}/coding_rate", history.recent_mean("coding", n), k)
        error_rate = record.error_rate
        if error_rate is not None:
            add(f"{tag}/error_rate", error_rate, k)
        add(f"{tag}/coding_saturated_fraction", record.saturated_fraction, k)
        for name, value in record.phi_stats().items():
            add(f"{tag}/{name}", value, k)

    def _figures(self, run, k, spikes, attention):
        from snn_cl.eval.plots import attention_figure, dictionary_figure

        detector, cfg = run.detector, run.detector.config
        boxes = run.data.boxes[run.held] if run.held is not None else np.zeros((0, 4))
        full = detector.attention_to_input(attention)
        self.writer.add_figure(
            f"{self.tag}/attention", attention_figure(full.numpy(), boxes, spikes.float().numpy()), k
        )
        self.writer.add_figure(
            f"{self.tag}/phi_atoms", dictionary_figure(run.record.phi, cfg.in_channels, cfg.kernel_size), k
        )


class Checkpoints(Observer):
    """The pass's whole state (detector, step, ``history``, held label, torch's RNG, the wall time
    spent so far) saved atomically to ``path`` every ``every`` steps and at the end; :meth:`resume`
    continues from it.

    ``fingerprint`` (optional) is stored with the state, in the file's header
    (:mod:`snn_cl._stored`); a file carrying another one is a run of another configuration, code or
    data and is not resumed (one-line notice; it is then replaced).  The header is compared before
    anything in the file is unpickled, and the state is read with ``torch.load(weights_only=True)``:
    a checkpoint runs no code.  A damaged or unreadable file is not resumed either (one-line notice
    naming it), and the pass starts afresh.
    """

    def __init__(self, path, history: History, every: int = 1000, fingerprint: str | None = None, tag: str = "learn"):
        self.path, self.history, self.every = Path(path), history, every
        self.fingerprint, self.tag = fingerprint, tag
        self.wall_before = 0.0  # wall time of the parts before the resumed state (set by resume)

    def _notice(self, why: str) -> None:
        log.warning(f"{self.tag}: {self.path} {why}: starting afresh")

    def resume(self, detector: ContinualDetector) -> tuple[int, int | None]:
        """Load the saved state into ``detector``, torch's RNG and the history; returns ``(first step,
        held frame)``, ``(0, None)`` when there is nothing of this run to resume (no file, a file of
        another run, a damaged one: the detector is then left as it was)."""
        import copy

        from snn_cl._stored import OtherRunError, StoredFileError, load_torch_state, read_torch_header

        if not self.path.exists():
            return 0, None
        try:
            saved, _ = load_torch_state(self.path, fingerprint=self.fingerprint)
            step, extra, rng = saved["step"], saved["extra"], saved["torch_rng"]
            history, phi_start, held = extra["history"], extra["phi_start"], extra["held"]
            if not (
                isinstance(step, int) and step >= 0 and isinstance(history, dict) and isinstance(rng, torch.Tensor)
            ):
                raise KeyError("step, history or torch_rng")
        except OtherRunError:
            from snn_cl._atomic import keep_aside

            try:
                made_by = read_torch_header(self.path).get("fingerprint")
            except StoredFileError:
                made_by = None
            why = f"{self.path} holds a run of another configuration, code or data: starting afresh"
            keep_aside(self.path.parent, [self.path.name], made_by, why, self.tag)
            return 0, None
        except StoredFileError as exc:
            self._notice(f"cannot be resumed ({exc.problem})")
            return 0, None
        except (KeyError, TypeError) as exc:
            self._notice(f"cannot be resumed (not a learner checkpoint: lacks {exc})")
            return 0, None
        before = copy.deepcopy(detector.checkpoint_state())
        try:
            detector.load_checkpoint_state(saved["detector"])
            torch.set_rng_state(rng)
        except Exception as exc:  # a state of another shape: the detector goes back to what it was
            detector.load_checkpoint_state(before)
            self._notice(f"cannot be resumed (its state does not fit this learner: {str(exc).splitlines()[0][:120]})")
            return 0, None
        self.history.values, self.history.phi_start = history, phi_start
        self.wall_before = float(extra.get("wall_s", 0.0))
        return step, held

    def on_step(self, run, k, spikes, attention):
        if (k + 1) % self.every == 0:
            self.save(run.detector, k + 1, run.held, run.wall_so_far())

    def on_end(self, run):
        self.save(run.detector, run.done, run.held, run.wall_before + run.wall_s)

    def save(self, detector: ContinualDetector, step: int, held: int | None, wall_s: float = 0.0) -> None:
        from snn_cl._stored import write_torch_state

        extra = {
            "history": self.history.values,
            "phi_start": self.history.phi_start,
            "held": held,
            "fingerprint": self.fingerprint,
            "wall_s": float(wall_s),  # the pass's wall time up to this step, resumed parts included
        }
        state = {
            "detector": detector.checkpoint_state(),
            "step": step,
            "extra": extra,
            "torch_rng": torch.get_rng_state(),
        }
        with atomic_path(self.path) as tmp:
            write_torch_state(tmp, state, {"fingerprint": self.fingerprint, "step": step, "kind": "learner checkpoint"})
