"""The contenders the protocol runs: one interface for what learns (or is trained) on a fold's
learning sequence and is then tested on its test sequence.

:func:`snn_cl.learn.run_protocol` runs every (seed, fold) the same way for every contender: it asks
the contender what made it (:meth:`Contender.made_by`, part of the fold's fingerprint), reuses the
fold's stored ``test.npz`` and ``learn.json`` when they carry that fingerprint, else calls
:meth:`Contender.learn` then :meth:`Contender.test` and stores both, then scores the test maps beside
the no-learning references (:mod:`snn_cl.eval.references`, scored on the same test run's event
density) with every registered metric (:mod:`snn_cl.eval.registry`).  The contenders here:

* :class:`LearnerContender` -- the continual learner (:class:`~snn_cl.learn.ContinualDetector`),
  shown the learning sequence once, on line, then tested with learning off;
* :class:`CNNContender` -- the paper's CNN contrast (:mod:`snn_cl.baselines`), trained offline on
  the learning sequence's frames (or on another data set's: ``FoldRun.train_seq``), optionally then
  fine-tuned on line over the learning sequence, its boxes drawn as attention maps.

A contender also runs its stored detector over another recording (:meth:`Contender.test_stored`:
the protocol's ``negatives``, a recording without people).

A contender of your own subclasses :class:`Contender`; ``make_detector`` (the protocol's factory)
returns it (docs/extending.md).  Its scores are stored under its own ``key`` (``<key>_peak_f1``).
"""

from __future__ import annotations

import abc
import logging
from dataclasses import dataclass, replace
from pathlib import Path

import torch

from snn_cl._atomic import keep_aside

from .detector import ContinualDetector
from .export import save_inference
from .loop import InputSettings, TestResult, learn_sequence, test_baseline, test_sequence

log = logging.getLogger(__name__)

__all__ = ["Contender", "FoldRun", "LearnerContender", "CNNContender", "as_contender", "contender_label"]

#: the learning summary's fields a learner's ``learn.json`` keeps
LEARN_FIELDS = (
    "steps",
    "wall_s",
    "simulated_s",
    "real_time_factor",
    "mean_loss",
    "pruned_fraction",
    "psi_frozen_fraction",
    "td_spike_rate",
    "coding_rate",
    "phi_norm_start",
    "phi_norm_end",
)


@dataclass
class FoldRun:
    """One (seed, fold) as a contender sees it: its folder, seed, sequences, fingerprints ``(learn,
    test)``, the input settings (``downsample``, ``dt_us``, ``label_source``, ``max_steps``) and the
    run's reporting (progress bar, TensorBoard ``writer``, ``tag``, checkpoint and log periods)."""

    fold_dir: Path
    seed: int
    learn_seq: object
    test_seq: object
    fingerprints: tuple[str, str]
    inputs: InputSettings  # how the sequences become the input (snn_cl.learn.InputSettings)
    progress: bool = False
    writer: object = None
    tag: str = "fold"
    checkpoint_every: int = 1000
    log_every: int = 50
    image_every: int = 1000
    #: the sequence a CNN trains on offline when it is not ``learn_seq`` (a data set from elsewhere)
    train_seq: object = None
    #: the fingerprint of the offline training alone (:meth:`Contender.offline_made_by`, the training
    #: sequence, the inputs, the code): the header of ``cnn.pt``; None for a contender without one
    offline_key: str | None = None

    @property
    def learn_key(self) -> str:
        return self.fingerprints[0]

    @property
    def offline_seq(self):
        """The sequence an offline training reads: ``train_seq``, else the learning sequence."""
        return self.learn_seq if self.train_seq is None else self.train_seq


class Contender(abc.ABC):
    """What the protocol runs on a fold: learn (or train) on the learning sequence, then test.

    Subclasses set ``key`` (the prefix of its scores in ``metrics.json``: lowercase, e.g. ``snn``),
    ``label`` (how plots and logs name it), ``trained`` (how it met the learning sequence, for the
    plots' legend) and ``window_steps`` (the event-density references' window, N_s steps), and
    implement :meth:`made_by`, :meth:`learn` and :meth:`test`.
    """

    key: str = "contender"
    label: str = "contender"
    trained: str = "trained"
    window_steps: int = 20
    #: files of a fold folder this contender writes beside test.npz and learn.json (set aside together)
    files: tuple[str, ...] = ()

    @abc.abstractmethod
    def made_by(self) -> dict:
        """A JSON-able description of everything that makes this contender's results (its whole
        configuration, its seed included): part of every fold's fingerprint."""

    @abc.abstractmethod
    def learn(self, fold: FoldRun) -> dict:
        """Learn (or train) on ``fold.learn_seq``; returns the learning row (``learn.json``; JSON-able)."""

    @abc.abstractmethod
    def test(self, fold: FoldRun, learn_row: dict) -> TestResult:
        """Test on ``fold.test_seq``: the attention map and the event density at every label frame
        (:class:`~snn_cl.learn.loop.TestResult`); may add test figures to ``learn_row``."""

    def network(self) -> dict | None:
        """The network's sizes as ``metrics.json``'s ``runs[i]["network"]`` (None: not reported)."""
        return None

    def offline_made_by(self) -> dict | None:
        """What makes an offline training this contender may share with other runs (None: it has
        none; :class:`CNNContender`: its config without the on-line fine-tuning)."""
        return None

    def test_stored(self, fold_dir: Path, sequence, inputs: InputSettings) -> TestResult:
        """The detector a finished fold stored in ``fold_dir``, run over ``sequence`` (the protocol's
        ``negatives``); a contender that stores none cannot be."""
        raise NotImplementedError(f"{type(self).__name__} stores no detector to run over another recording")


class LearnerContender(Contender):
    """The continual learner (paper): one pass over the learning sequence, learning on line
    (checkpointed, resumable), the learned network saved for inference (``inference.pt``), then the
    test sequence with learning off."""

    key, label, trained = "snn", "SNN", "learned"
    files = ("inference.pt",)

    def __init__(self, detector: ContinualDetector):
        self.detector = detector
        self.window_steps = detector.config.window_steps

    def made_by(self) -> dict:
        return self.detector.config.to_dict()

    def learn(self, fold: FoldRun) -> dict:
        torch.manual_seed(fold.seed)  # every random draw of the (seed, fold) follows the seed
        summary = learn_sequence(
            self.detector,
            fold.learn_seq,
            fold.inputs,
            progress=fold.progress,
            writer=fold.writer,
            checkpoint=fold.fold_dir / "checkpoint.pt",
            checkpoint_every=fold.checkpoint_every,
            log_every=fold.log_every,
            image_every=fold.image_every,
            tag=f"{fold.tag}/learn",
            fingerprint=fold.learn_key,
        )
        # the learned network, ~0.5 MB (snn_cl.learn.export)
        save_inference(self.detector, fold.fold_dir / "inference.pt")
        return {k: getattr(summary, k) for k in LEARN_FIELDS}

    def test(self, fold: FoldRun, learn_row: dict) -> TestResult:
        return test_sequence(self.detector, fold.test_seq, fold.inputs, progress=fold.progress)

    def test_stored(self, fold_dir: Path, sequence, inputs: InputSettings) -> TestResult:
        from .export import load_inference

        return test_sequence(load_inference(fold_dir / "inference.pt"), sequence, inputs, progress=False)

    def network(self) -> dict:
        cfg = self.detector.config
        return {
            "kernel_size": cfg.kernel_size,
            "stride": cfg.stride,
            "n_kernels": cfg.n_kernels,
            "readout_kernel": cfg.readout_kernel,
            "grid": list(self.detector.grid),
            "parameter_bytes": self.detector.parameter_bytes(),
        }


class CNNContender(Contender):
    """A CNN baseline (:class:`snn_cl.baselines.BaselineConfig`) trained offline on the learning
    sequence's frames, or on ``FoldRun.train_seq``'s (a data set from elsewhere), resuming from
    ``cnn.pt`` (written after every epoch; a file of another run is set aside); with
    ``config.finetune``, then fine-tuned on line over the learning sequence in one unshuffled pass
    (:func:`snn_cl.baselines.finetune_online`, saved as ``cnn_finetuned.pt``); tested on the test
    sequence's frames, scored beside the same references.  ``window_steps``: the references' window
    (the learner's N_s).  ``offline_from``: a finished CNN run's folder whose ``seed<s>/fold<i>/cnn.pt``
    is this fold's offline training (it must carry this fold's offline fingerprint: the same
    training set, offline settings, seed, inputs and code), so one offline training serves several
    test settings and the fine-tuned variant."""

    files = ("cnn.pt", "cnn_finetuned.pt")

    def __init__(self, config, window_steps: int, offline_from=None):
        self.config = config
        self.window_steps = int(window_steps)
        self.offline_from = None if offline_from is None else Path(offline_from)
        tuned = bool(config.finetune)
        self.key = f"cnn_{config.modality}" + ("_finetuned" if tuned else "")
        self.label = contender_label(self.key)
        self.trained = "offline, then on line" if tuned else "trained offline"
        self.frames = None

    def made_by(self) -> dict:
        baseline = self.config.to_dict()
        if not baseline.get("finetune"):  # the fields of on-line fine-tuning (unused here) leave the
            baseline = _without_finetune(baseline)  # fingerprint as it was
        return {"baseline": baseline, "window_steps": self.window_steps}

    def offline_made_by(self) -> dict:
        return {"baseline": _without_finetune(self.config.to_dict()), "window_steps": self.window_steps}

    def _offline_config(self):
        """The config of the offline training: the fine-tuning fields at their defaults, so the
        offline training of ``cnn_dvs`` and of ``cnn_dvs_finetune`` is one and the same."""
        from snn_cl.baselines import BaselineConfig

        defaults = BaselineConfig()
        return replace(self.config, **{k: getattr(defaults, k) for k in _finetune_fields(self.config.to_dict())})

    def learn(self, fold: FoldRun) -> dict:
        from snn_cl.baselines import frame_set, train_baseline

        inputs, tag = fold.inputs, fold.tag
        offline_key = fold.offline_key or fold.learn_key
        frames = frame_set(
            fold.offline_seq, self.config.modality, downsample=inputs.downsample, label_source=inputs.label_source
        )
        checkpoint = fold.fold_dir / "cnn.pt"
        if self.offline_from is not None:
            self._copy_offline(fold, checkpoint, offline_key)
        if checkpoint.exists():
            from snn_cl._stored import StoredFileError, read_torch_header

            # the header alone, read without unpickling: a file of another run is never loaded
            try:
                made_by = read_torch_header(checkpoint).get("fingerprint")
            except StoredFileError as exc:
                log.warning(f"{tag}: {checkpoint} is damaged ({exc.problem}): training again")
                checkpoint.unlink()
            else:
                if made_by != offline_key:
                    why = f"{checkpoint} was made by another run: training again"
                    keep_aside(fold.fold_dir, ["cnn.pt"], made_by, why, tag)
        self.trained_model = train_baseline(
            frames,
            self._offline_config(),
            checkpoint=checkpoint,
            progress=fold.progress,
            writer=fold.writer,
            checkpoint_extra={"fingerprint": offline_key},
        )
        trained = self.trained_model
        row = {
            "detector": self.key,
            "train_sequence": frames.name,
            "train_frames": len(frames),
            "epochs": self.config.epochs,
            "wall_s": trained.wall_s,
            "final_loss": trained.history["loss"][-1],
            "parameter_bytes": trained.model.parameter_bytes(),
        }
        if self.config.finetune:
            row.update(self._finetune(fold))
        return row

    def _copy_offline(self, fold: FoldRun, checkpoint: Path, offline_key: str) -> None:
        """``offline_from``'s training of this (seed, fold) copied into the fold's folder, after its
        header (read without unpickling) shows it is the training this fold would do."""
        import shutil

        from snn_cl._atomic import atomic_path
        from snn_cl._stored import StoredFileError, read_torch_header

        source = self.offline_from / fold.fold_dir.parent.name / fold.fold_dir.name / "cnn.pt"
        try:
            header = read_torch_header(source)
        except (StoredFileError, OSError) as exc:
            raise ValueError(
                f"baseline.offline_from: {source}: no finished offline training to reuse ({exc})"
            ) from None
        if header.get("fingerprint") != (fold.offline_key or fold.learn_key):
            raise ValueError(
                f"baseline.offline_from: {source} was trained by another configuration, training set, seed or "
                f"code than this run's {fold.tag} would train"
            )
        if header.get("epoch") != self.config.epochs:
            raise ValueError(
                f"baseline.offline_from: {source} stopped after epoch {header.get('epoch')} of {self.config.epochs}"
            )
        try:
            present = checkpoint.exists() and read_torch_header(checkpoint).get("fingerprint") == header["fingerprint"]
        except StoredFileError:
            present = False
        if not present:
            with atomic_path(checkpoint) as tmp:
                shutil.copyfile(source, tmp)

    def _finetune(self, fold: FoldRun) -> dict:
        """The offline CNN fine-tuned on line over the learning sequence (``cnn_finetuned.pt``, reused
        when it carries the fold's learn fingerprint); returns the pass's cost (learn.json's fields)."""
        from snn_cl.baselines import finetune_online, frame_set, load_baseline, save_baseline

        tuned_file = fold.fold_dir / "cnn_finetuned.pt"
        try:  # tensors and plain values only (weights_only): nothing in the file is executed
            stored = torch.load(tuned_file, map_location="cpu", weights_only=True) if tuned_file.exists() else {}
        except Exception:  # noqa: BLE001 - a damaged file is made again
            stored = {}
        if stored.get("fingerprint") == fold.learn_key and isinstance(stored.get("finetune"), dict):
            self.trained_model, cost = load_baseline(tuned_file), stored["finetune"]
        else:
            inputs = fold.inputs
            stream = frame_set(
                fold.learn_seq, self.config.modality, downsample=inputs.downsample, label_source=inputs.label_source
            )
            self.trained_model, cost = finetune_online(
                self.trained_model, stream, self.config, progress=fold.progress, writer=fold.writer
            )
            save_baseline(self.trained_model, tuned_file, {"fingerprint": fold.learn_key, "finetune": cost})
        return {"finetune_sequence": fold.learn_seq.name, **cost}

    def test(self, fold: FoldRun, learn_row: dict) -> TestResult:
        result = test_baseline(
            self.trained_model, fold.test_seq, fold.inputs, window_steps=self.window_steps, progress=fold.progress
        )
        learn_row["test_ms_per_frame"] = result.ms_per_frame
        return result

    def test_stored(self, fold_dir: Path, sequence, inputs: InputSettings) -> TestResult:
        from snn_cl.baselines import load_baseline

        trained = load_baseline(fold_dir / ("cnn_finetuned.pt" if self.config.finetune else "cnn.pt"))
        return test_baseline(trained, sequence, inputs, window_steps=self.window_steps, progress=False)


def contender_label(key: str) -> str:
    """How reports name a contender from its key (``metrics.json``'s ``detector``): ``snn`` -> ``SNN``,
    ``cnn_dvs`` -> ``CNN-DVS``, ``cnn_dvs_finetuned`` -> ``CNN-DVS fine-tuned``; another key as it is."""
    if not key.startswith("cnn_"):
        return {"snn": "SNN"}.get(key, key)
    modality = key.split("_")[1].upper()
    return f"CNN-{modality}" + (" fine-tuned" if key.endswith("_finetuned") else "")


def _finetune_fields(baseline: dict) -> list[str]:
    return [k for k in baseline if k.startswith("finetune")]


def _without_finetune(baseline: dict) -> dict:
    return {k: v for k, v in baseline.items() if not k.startswith("finetune")}


def as_contender(made, seed: int, baseline=None, offline_from=None) -> Contender:
    """What ``make_detector`` gave, as a contender: a :class:`Contender` as it is, a
    :class:`ContinualDetector` as the learner -- or, with ``baseline`` (a
    :class:`snn_cl.baselines.BaselineConfig`), the CNN of that config with the seed ``seed`` beside
    the learner's reference window (``offline_from``: :class:`CNNContender`'s)."""
    if isinstance(made, Contender):
        if baseline is not None:
            raise ValueError("run_protocol: baseline= names a CNN to run, and make_detector gave a Contender")
        return made
    if not isinstance(made, ContinualDetector):
        raise TypeError(
            f"run_protocol: make_detector must return a ContinualDetector or a Contender, got {type(made).__name__}"
        )
    if baseline is None:
        return LearnerContender(made)
    return CNNContender(replace(baseline, seed=seed), made.config.window_steps, offline_from)
