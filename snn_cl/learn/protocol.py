"""The paper's learn-on-one / test-on-another protocol (section ``expres``), over seeds, with its
reference and its outputs.

For each seed and each fold ``(learn, test)`` a fresh :class:`ContinualDetector` (initialised from
that seed) is shown the learning sequence once, in order, then learning stops and the test sequence
is run; at each test label time the attention map (interpolated back to H x W) and the
**references that learn nothing** (:mod:`snn_cl.eval.references`: the naive event density -- events
per pixel in the same N_s-step window, normalised -- and the density blurred at the people's scale;
the strongest on the tuning split is "the reference", ``EvalSettings.reference``) are scored by the
same post-processing (threshold d_th + DBSCAN, :mod:`snn_cl.eval`).  Per seed,
the averaged PR curve is the mean of the folds' P and R at each d_th (paper) and its peak F1 is that
seed's 3-fold figure.  Over seeds, every figure is a mean with a 95 % Student-t interval, and SNN -
density and SNN - reference paired differences (:mod:`snn_cl.eval.stats`): one learning run's peak F1 moves by about
+-0.06 with a rounding-level change (docs/lab/decisions.md, "Spike-driven kernels"), so a single
seed is an anecdote.

Outputs in ``out_dir`` (all written atomically; a rerun resumes):

* ``seed<s>/fold<i>/checkpoint.pt`` — the learner's whole state while it learns (resume mid-sequence);
* ``seed<s>/fold<i>/inference.pt`` — the learned network for inference only (:func:`snn_cl.learn.load_inference`);
* ``seed<s>/fold<i>/test.npz`` — the test maps, density maps and boxes;
* ``seed<s>/fold<i>/learn.json`` — the learning run's summary;
* ``seed<s>/fold<i>/pr.png``, ``montage.png`` — the fold's PR curves and attention montage;
* ``pr.png`` — the seed-mean averaged curves of the SNN and of every reference with 95 % bands;
* ``metrics.json`` — every (seed, fold) peak F1 of the SNN and the references, each seed's
  averaged-curve peak, means with intervals and the paired difference, P/R arrays, config, code
  version, seeds;
* ``tb/`` — TensorBoard scalars, attention figures, PR curves;
* with a CNN contender: ``seed<s>/fold<i>/cnn.pt`` (the offline training, resumed from) and, with
  on-line fine-tuning, ``cnn_finetuned.pt`` (the CNN that was tested);
* with ``negatives`` (a recording without people): ``seed<s>/fold<i>/negatives.npz`` -- the fold's
  stored detector and the references run over it, scored as **false alarms per frame** at each
  detector's peak threshold on the test folds (``metrics.json``'s ``negatives``).

**Where each fold learns.**  The learner learns on the fold's learning sequence.  A CNN trains
offline on it too, unless ``train_keys`` names another sequence per fold (a data set from elsewhere:
another scene, another sensor setting); with ``BaselineConfig.finetune`` it is then fine-tuned on
line over the fold's learning sequence, once, in order (:func:`snn_cl.baselines.finetune_online`).

**Results are keyed to what made them.**  Each of a fold's files carries a fingerprint: a sha256
of the learner's whole configuration (seed included), the learning sequence's content digest
(events, boxes, labels: :meth:`snn_cl.data.Sequence.content_digest`), the input settings
(downsampling, dt, label source, step limit) and the digest of the package's source code
(:func:`code_digest`); ``test.npz`` adds the test sequence's digest.  A file is reused only when its
fingerprint matches; otherwise it is recomputed, with a one-line notice, and replaced.  Scores are
always recomputed from ``test.npz``, so a change of the ``eval`` settings only rescores.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import json
import logging
import os
import subprocess
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from snn_cl._atomic import atomic_path, keep_aside
from snn_cl._optional import require
from snn_cl.eval.settings import EvalSettings
from snn_cl.eval.stats import mean_interval, paired_difference

from .contenders import CNNContender, Contender, FoldRun, LearnerContender, as_contender
from .detector import ContinualDetector
from .loop import InputSettings, TestResult, _input_settings

log = logging.getLogger(__name__)

__all__ = [
    "EvalSettings",
    "run_protocol",
    "run_fold",
    "run_contender_fold",
    "score_fold",
    "FoldScore",
    "write_fold_report",
    "summarize",
    "write_report",
    "code_version",
    "code_digest",
    "platform_info",
    "fold_fingerprints",
    "PAPER_FOLDS",
    "seed_list",
    "load_test",
    "negatives_curves",
    "negatives_fingerprint",
]

#: the key of the recording without people among the protocol's sequences
_NEGATIVES = "negatives (a recording without people)"
#: the paper's 3 folds on three acquisitions: learn 0 -> test 1, 1 -> 2, 2 -> 0
PAPER_FOLDS = ((0, 1), (1, 2), (2, 0))
_PACKAGE = Path(__file__).resolve().parents[1]


def code_version() -> dict:
    """The package version, the source digest and, when run from a git checkout, the commit (and
    whether it is dirty)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        out = {"package": version("snn-cl")}
    except PackageNotFoundError:
        out = {"package": None}
    out["source_sha256"] = code_digest()
    root = _PACKAGE.parent
    # git looks no higher than the package's own folder (an installed package inside someone else's
    # repository is not that repository's code), and runs no command a repository's config names
    # (core.fsmonitor is run by `git status`)
    git = ["git", "-c", "core.fsmonitor=false", "-C", str(root)]
    env = {**os.environ, "GIT_CEILING_DIRECTORIES": str(root.parent)}
    try:
        commit = subprocess.run(
            [*git, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10, env=env
        ).stdout.strip()
        dirty = subprocess.run(
            [*git, "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
            env=env,
        ).stdout.strip()
        out.update(commit=commit or None, dirty=bool(dirty))
    except (OSError, subprocess.SubprocessError):
        out.update(commit=None, dirty=None)
    return out


#: the variables that restrict the instruction sets torch's CPU libraries dispatch to (ATen, oneDNN, MKL)
ISA_VARIABLES = ("ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA", "MKL_ENABLE_INSTRUCTIONS", "MKL_CBWR")


def platform_info() -> dict:
    """What computed a run: the CPU (model name, its AVX flags), the instruction set torch's kernels
    dispatch to and the variables that restrict it, torch's version and threads.  A learner whose path
    runs through oneDNN's convolution (``model.sparse_kernels=false``) gets other floating-point bits
    on an AVX-512 and an AVX2 CPU, and a spiking network turns such bits into other spikes
    (docs/model.md, "Performance": "Across CPUs"), so results from two machines are two blocks, not one sample."""
    import platform

    import torch

    cpu, flags = platform.processor() or None, set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            name, _, value = line.partition(":")
            if name.strip() == "model name" and cpu in (None, "", platform.machine()):
                cpu = value.strip()
            elif name.strip() == "flags":
                flags = set(value.split())
                break
    except OSError:
        pass
    return {
        "machine": platform.machine(),
        "cpu": cpu,
        "cpu_avx_flags": sorted(f for f in flags if f.startswith("avx")),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "isa_variables": {k: os.environ[k] for k in ISA_VARIABLES if k in os.environ},
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
    }


@functools.lru_cache(maxsize=1)
def code_digest() -> str:
    """sha256 (hex) of the package's source files (``snn_cl/**/*.py`` and kernel sources), read once
    per process: part of every result's fingerprint, so results of other code are never reused."""
    digest = hashlib.sha256()
    for path in sorted(p for p in _PACKAGE.rglob("*") if p.suffix in (".py", ".cpp", ".h") and p.is_file()):
        digest.update(str(path.relative_to(_PACKAGE)).encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()


def _sha256_json(value) -> str:
    text = json.dumps(value, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def fold_fingerprints(
    learner: dict, learn_sequence_digest: str, test_sequence_digest: str, inputs: dict
) -> tuple[str, str]:
    """``(learn, test)`` fingerprints of one (seed, fold): see the module docstring."""
    learn = _sha256_json(
        {"learner": learner, "learn_sequence": learn_sequence_digest, "inputs": inputs, "code": code_digest()}
    )
    return learn, _sha256_json({"learn": learn, "test_sequence": test_sequence_digest})


def seed_list(seeds) -> list[int]:
    """``seeds`` as a list: an int ``n`` means ``0 .. n - 1``; a list is kept (distinct ints >= 0)."""
    if isinstance(seeds, bool):
        raise ValueError(f"seeds: expected a count >= 1 or a list of distinct integers >= 0, got {seeds!r}")
    if isinstance(seeds, (int, np.integer)):
        if seeds < 1:
            raise ValueError(f"seeds: expected a count >= 1 or a list of distinct integers >= 0, got {seeds!r}")
        return list(range(int(seeds)))
    values = list(seeds)
    if (
        not values
        or any(isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0 for v in values)
        or len(set(values)) != len(values)
    ):
        raise ValueError(f"seeds: expected a count >= 1 or a list of distinct integers >= 0, got {seeds!r}")
    return [int(v) for v in values]


def _save_test(path: Path, result: TestResult, fingerprint: str) -> None:
    counts = np.array([len(b) for b in result.boxes], dtype=np.int64)
    flat = (
        np.concatenate([np.asarray(b, dtype=np.float64).reshape(-1, 4) for b in result.boxes])
        if counts.sum()
        else np.zeros((0, 4))
    )
    with atomic_path(path, ".tmp.npz") as tmp:
        np.savez_compressed(
            tmp,
            name=np.array(result.name),
            frame_times=result.frame_times,
            attention=result.attention,
            attention_cells=result.attention_cells,
            density=result.density,
            box_counts=counts,
            boxes=flat,
            event_frames=result.event_frames,
            real_time_factor=np.array(np.nan if result.real_time_factor is None else result.real_time_factor),
            fingerprint=np.array(fingerprint),
        )


_TEST_ARRAYS = (
    "name",
    "frame_times",
    "attention",
    "attention_cells",
    "density",
    "box_counts",
    "boxes",
    "event_frames",
    "real_time_factor",
)


def _stored_fingerprint(path: Path) -> str | None:
    """The fingerprint a fold file carries (None: missing, or from before fingerprints); a file that
    cannot be read raises :class:`snn_cl._stored.StoredFileError` naming it."""
    from snn_cl._stored import StoredFileError, read_json_object

    if not path.exists():
        return None
    if path.suffix != ".npz":
        return read_json_object(path).get("fingerprint")
    try:
        with np.load(path, allow_pickle=False) as z:
            return str(z["fingerprint"]) if "fingerprint" in z.files else None
    except Exception as exc:  # zipfile / zlib / numpy errors of a truncated or foreign file
        raise StoredFileError(path, f"unreadable ({type(exc).__name__}: {str(exc)[:120]})") from None


def load_test(path) -> TestResult:
    """A fold's ``test.npz`` as a :class:`TestResult`; a damaged file (truncated, a member failing its
    CRC-32, arrays missing or of the wrong shapes) raises :class:`snn_cl._stored.StoredFileError`."""
    from snn_cl._stored import StoredFileError

    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in _TEST_ARRAYS if k not in z.files]
            if missing:
                raise StoredFileError(path, f"lacks the arrays {', '.join(missing)}")
            a = {k: z[k] for k in _TEST_ARRAYS}  # every member read whole: its CRC-32 is checked
    except StoredFileError:
        raise
    except Exception as exc:  # zipfile (bad CRC, truncated), zlib, numpy errors
        raise StoredFileError(path, f"unreadable ({type(exc).__name__}: {str(exc)[:120]})") from None
    counts, n = a["box_counts"], len(a["frame_times"])
    shapes_fit = (
        a["attention"].shape[0] == a["density"].shape[0] == a["event_frames"].shape[0] == n == len(counts)
        and a["attention"].shape == a["density"].shape
        and a["boxes"].ndim == 2
        and int(counts.sum()) == a["boxes"].shape[0]
    )
    if not shapes_fit:
        raise StoredFileError(path, "its arrays do not fit together (frames, maps and boxes differ in number)")
    boxes = np.split(a["boxes"], np.cumsum(counts)[:-1]) if len(counts) else []
    rtf = float(a["real_time_factor"])
    return TestResult(
        str(a["name"]),
        a["frame_times"],
        a["attention"],
        a["attention_cells"],
        a["density"],
        boxes,
        a["event_frames"],
        None if np.isnan(rtf) else rtf,
    )


def _curve_json(curve) -> dict:
    return {
        "thresholds": curve.thresholds.tolist(),
        "precision": curve.precision.tolist(),
        "recall": curve.recall.tolist(),
        "tp": curve.tp.tolist(),
        "fp": curve.fp.tolist(),
        "fn": curve.fn.tolist(),
    }


def _add_pr_curve(writer, tag: str, curve, step: int = 0) -> None:
    n = len(curve.thresholds)
    # TensorBoard wants counts ordered by increasing threshold and a TN count (undefined here: 0)
    writer.add_pr_curve_raw(
        tag, curve.tp, curve.fp, np.zeros(n), curve.fn, curve.precision, curve.recall, step, num_thresholds=n
    )


#: a fold's result files (the checkpoint is kept aside by the learner's checkpoints, cnn.pt here)
_FOLD_FILES = ("test.npz", "learn.json", "inference.pt", "pr.png", "montage.png", "cnn.pt", "negatives.npz")


def _stored_fold(fold_dir: Path, fingerprints, tag: str, files=()) -> tuple[TestResult, dict] | None:
    """A fold's stored ``(test result, learning row)`` when both files carry ``fingerprints`` and
    read whole; else None, after removing a stale or damaged ``test.npz`` with a one-line notice
    naming the file (it is recomputed)."""
    from snn_cl._stored import StoredFileError, read_json_object

    learn_key, test_key = fingerprints
    test_file, learn_file = fold_dir / "test.npz", fold_dir / "learn.json"
    if not test_file.exists():
        return None
    try:
        stored_learn = _stored_fingerprint(learn_file)
        if _stored_fingerprint(test_file) == test_key and stored_learn == learn_key:
            return load_test(test_file), read_json_object(learn_file, ("fingerprint",))
    except StoredFileError as exc:
        log.warning(f"{tag}: {exc.path} is damaged ({exc.problem}): recomputing")
        exc.path.unlink(missing_ok=True)
        return None
    keep_aside(
        fold_dir,
        list(dict.fromkeys((*_FOLD_FILES, *files))),
        stored_learn,
        f"the results in {fold_dir} were made by another configuration, code or data: recomputing",
        tag,
    )
    return None


def _keep_other_learn_row(fold_dir: Path, learn_key: str, tag: str) -> None:
    """A ``learn.json`` of another learning run (its test never finished) is kept aside, not overwritten."""
    from snn_cl._stored import StoredFileError

    try:
        stored = _stored_fingerprint(fold_dir / "learn.json")
    except StoredFileError:
        return  # damaged: replaced
    if stored is not None and stored != learn_key:
        keep_aside(fold_dir, ["learn.json"], stored, f"{fold_dir / 'learn.json'} is of another configuration", tag)


def run_contender_fold(contender: Contender, fold: FoldRun) -> tuple[TestResult, dict]:
    """Learn (or train) and test one contender on one (seed, fold): returns its test result and
    learning row.

    ``fold.fold_dir``'s ``test.npz`` and ``learn.json`` are reused when both carry
    ``fold.fingerprints`` (``(learn, test)``, :func:`fold_fingerprints`); otherwise they are
    recomputed, with a one-line notice (the contender resumes what it can: the learner from
    ``checkpoint.pt``, a CNN from ``cnn.pt``, each when it carries the learn fingerprint).
    """
    learn_key, test_key = fold.fingerprints
    stored = _stored_fold(fold.fold_dir, fold.fingerprints, fold.tag, contender.files)
    if stored is not None:
        return stored
    learn_row = contender.learn(fold)
    result = contender.test(fold, learn_row)
    learn_row["fingerprint"] = learn_key
    _keep_other_learn_row(fold.fold_dir, learn_key, fold.tag)
    with atomic_path(fold.fold_dir / "learn.json") as tmp:
        tmp.write_text(json.dumps(learn_row, indent=1))
    _save_test(fold.fold_dir / "test.npz", result, test_key)
    return result, learn_row


def run_fold(
    fold_dir: Path,
    seed: int,
    learn_seq,
    test_seq,
    fingerprints,
    *,
    inputs: InputSettings,
    progress: bool,
    writer,
    checkpoint_every: int,
    log_every: int,
    image_every: int,
    tag: str,
    detector: ContinualDetector,
) -> tuple[TestResult, dict]:
    """Learn and test one (seed, fold) of the learner: :func:`run_contender_fold` of a
    :class:`~snn_cl.learn.contenders.LearnerContender`."""
    fold = FoldRun(
        fold_dir, seed, learn_seq, test_seq, fingerprints, inputs, progress, writer, tag, checkpoint_every,
        log_every, image_every,
    )  # fmt: skip
    return run_contender_fold(LearnerContender(detector), fold)


def run_baseline_fold(
    fold_dir: Path,
    seed: int,
    learn_seq,
    test_seq,
    fingerprints,
    *,
    baseline,
    window_steps: int,
    inputs: InputSettings,
    progress: bool,
    writer,
    tag: str,
) -> tuple[TestResult, dict]:
    """Train a CNN baseline offline on the learning sequence and test it (one (seed, fold)):
    :func:`run_contender_fold` of a :class:`~snn_cl.learn.contenders.CNNContender` (``baseline``, a
    :class:`snn_cl.baselines.BaselineConfig`, its seed replaced by ``seed``)."""
    from dataclasses import replace

    fold = FoldRun(fold_dir, seed, learn_seq, test_seq, fingerprints, inputs, progress, writer, tag)
    return run_contender_fold(CNNContender(replace(baseline, seed=seed), window_steps), fold)


@dataclass(frozen=True)
class FoldScore:
    """One (seed, fold)'s PR curves: the detector's attention, every no-learning reference's
    (``references``: ``{spec: curve}``, the naive event density first; :mod:`snn_cl.eval.references`)
    and, with ``EvalSettings.refine``, the detector's attention refined under it (else ``None``).
    ``reference`` names the one a learner is judged against (``EvalSettings.reference``)."""

    snn: object  # PRCurve
    references: dict  # {spec: PRCurve}
    refined: object = None  # PRCurve or None
    reference: str = "density"
    negatives: dict | None = None  # negatives_curves(): the fold's detector on a recording without people

    @property
    def density(self):
        """The naive event-density reference's curve."""
        return self.references["density"]

    @property
    def strongest(self):
        """The curve of "the reference" (``reference``)."""
        return self.references[self.reference]


def reference_curves(result: TestResult, settings: EvalSettings = EvalSettings()) -> dict:
    """``{spec: PRCurve}`` of every reference of ``settings`` on a fold's test maps (they learn
    nothing: one set per test sequence and window, whatever the seed)."""
    from snn_cl.eval import pr_curve
    from snn_cl.eval.references import reference_maps

    kw = settings.pr_kwargs()
    return {
        spec: pr_curve(list(reference_maps(result.density, spec)), result.boxes, **kw) for spec in settings.references
    }


def score_fold(result: TestResult, settings: EvalSettings = EvalSettings(), references=None) -> FoldScore:
    """Score a fold's test maps (threshold + DBSCAN, :func:`snn_cl.eval.pr_curve`) with ``settings``.

    Scores come only from the test result (a fold's ``test.npz``), so a change of the eval settings
    rescores without learning or testing again.  ``references``: the references' curves when
    already scored (:func:`reference_curves`), else they are scored here.
    """
    from snn_cl.eval import pr_curve

    kw = settings.pr_kwargs()
    snn = pr_curve(list(result.attention), result.boxes, **kw)
    if references is None:
        references = reference_curves(result, settings)
    refined = refined_curve(result, settings) if settings.refine != "none" else None
    return FoldScore(snn, dict(references), refined, settings.reference)


def negatives_fingerprint(learn_fingerprint: str, negatives_digest: str) -> str:
    """The fingerprint of a fold's ``negatives.npz``: what made the detector and the recording's digest."""
    return _sha256_json({"learn": learn_fingerprint, "negatives": negatives_digest})


def negatives_curves(result: TestResult, settings: EvalSettings = EvalSettings(), references=None) -> dict:
    """The curves of a detector on a recording without people (``result``: its test there): only the
    frames in which the oracle found nobody are kept, so every cluster is a false alarm and each
    curve's ``fp`` is the false alarms at each d_th.  ``{"frames": kept, "frames_total", "detector":
    PRCurve, "references": {spec: PRCurve}}`` (``references``: already scored, else scored here)."""
    from dataclasses import replace

    from snn_cl.eval import pr_curve

    empty = [i for i, boxes in enumerate(result.boxes) if len(boxes) == 0]
    if not empty:
        raise ValueError(f"{result.name}: the oracle finds people in every frame; no frame to count false alarms on")
    kept = replace(
        result,
        attention=result.attention[empty],
        density=result.density[empty],
        boxes=[np.zeros((0, 4)) for _ in empty],
    )
    detector = pr_curve(list(kept.attention), kept.boxes, **settings.pr_kwargs())
    if references is None:
        references = reference_curves(kept, settings)
    return {"frames": len(empty), "frames_total": len(result.boxes), "detector": detector, "references": references}


def _run_negatives(contender: Contender, fold: FoldRun, negatives, digest: str) -> TestResult:
    """The fold's stored detector on the recording without people: ``negatives.npz``, reused when it
    carries the fold's fingerprint with the recording's digest, else made and saved."""
    path = fold.fold_dir / "negatives.npz"
    fingerprint = negatives_fingerprint(fold.learn_key, digest)
    if path.exists():
        from snn_cl._stored import StoredFileError

        try:
            if _stored_fingerprint(path) == fingerprint:
                return load_test(path)
            log.warning(f"{fold.tag}: {path} was made by another detector or recording: recomputing")
        except StoredFileError as exc:
            log.warning(f"{fold.tag}: {exc.path} is damaged ({exc.problem}): recomputing")
    result = contender.test_stored(fold.fold_dir, negatives, fold.inputs)
    _save_test(path, result, fingerprint)
    return result


def refined_curve(result: TestResult, settings: EvalSettings):
    """The PR curve of a fold's attention refined (with its events) under ``settings.refine``
    (:func:`snn_cl.eval.refine.refine_maps`), scored with ``settings``."""
    from snn_cl.eval import pr_curve
    from snn_cl.eval.refine import refine_maps

    reference = None
    if settings.refine == "reference":
        from snn_cl.eval.references import reference_maps

        reference = reference_maps(result.density, settings.reference)
    maps = refine_maps(result.attention, result.density, settings.refine, reference=reference)
    return pr_curve(list(maps), result.boxes, **settings.pr_kwargs())


def _per_fold(prefix: str, curves) -> dict:
    """``{f"{prefix}_{metric}_per_fold": [value per curve]}`` of every registered metric."""
    from snn_cl.eval.registry import metrics

    return {f"{prefix}_{m.name}_per_fold": [m(c) for c in curves] for m in metrics()}


def _of_references(references: dict) -> dict:
    """``{f"references_{metric}": {spec: value}}`` of every registered metric on every reference's curve."""
    from snn_cl.eval.registry import metrics

    return {f"references_{m.name}": {spec: m(curve) for spec, curve in references.items()} for m in metrics()}


def _run_row(
    seed: int, fold: int, learn_key, test_key, result: TestResult, learn_row: dict, score: FoldScore, key: str = "snn"
) -> dict:
    """A (seed, fold)'s entry of ``metrics.json``'s ``runs`` (the contender's scores under ``key``)."""
    from snn_cl.eval.registry import score_curve

    row = {
        "seed": seed,
        "fold": fold,
        "learn_sequence": str(learn_key),
        "test_sequence": str(test_key),
        "test_name": result.name,
        **score_curve(score.snn, key),
        **score_curve(score.density, "density"),
        "reference": score.reference,
        **score_curve(score.strongest, "reference"),
        **_of_references(score.references),
        "test_frames": len(result.boxes),
        "test_boxes": int(sum(len(b) for b in result.boxes)),
        "test_real_time_factor": result.real_time_factor,
        "learn_stats": learn_row,
        f"{key}_curve": _curve_json(score.snn),
        "density_curve": _curve_json(score.density),
        "reference_curve": _curve_json(score.strongest),
    }
    if score.refined is not None:
        row.update(score_curve(score.refined, "refined"))
        row["refined_curve"] = _curve_json(score.refined)
    if score.negatives is not None:
        neg = score.negatives
        row["negatives"] = {
            "frames": neg["frames"],
            "frames_total": neg["frames_total"],
            "fp": neg["detector"].fp.tolist(),
            "references_fp": {spec: curve.fp.tolist() for spec, curve in neg["references"].items()},
        }
    return row


def write_fold_report(
    fold_dir: Path,
    tag: str,
    title: str,
    result: TestResult,
    score: FoldScore,
    writer=None,
    detector_name: str = "SNN",
    key: str = "snn",
    trained: str | None = None,
) -> None:
    """A fold's ``pr.png`` and ``montage.png``, and (with a ``writer``) its TensorBoard scores (every
    registered metric: ``<tag>/<key>_<metric>``), curves and attention montage.  ``trained``: how the
    contender met the learning sequence (default: ``learned`` for the SNN, else ``trained offline``)."""
    from snn_cl.eval.plots import attention_montage, plot_pr_curves
    from snn_cl.eval.references import reference_label
    from snn_cl.eval.registry import score_curve

    trained = trained or ("learned" if detector_name == "SNN" else "trained offline")
    curves = {f"{detector_name} ({trained})": score.snn}
    curves.update({f"{reference_label(spec)} (no learning)": curve for spec, curve in score.references.items()})
    plot_pr_curves(curves, fold_dir / "pr.png", title=title)
    attention_montage(result.attention, result.boxes, fold_dir / "montage.png", events=result.event_frames)
    if writer is not None:
        from snn_cl.eval.plots import attention_montage_figure

        for prefix, curve in ((key, score.snn), ("density", score.density), ("reference", score.strongest)):
            for name, value in score_curve(curve, prefix).items():
                writer.add_scalar(f"{tag}/{name}", value, 0)
        _add_pr_curve(writer, f"{tag}/{key}", score.snn)
        _add_pr_curve(writer, f"{tag}/density", score.density)
        _add_pr_curve(writer, f"{tag}/reference", score.strongest)
        writer.add_figure(
            f"{tag}/test_attention",
            attention_montage_figure(result.attention, result.boxes, events=result.event_frames),
            0,
        )


def _comparison(key: str, own, density, strongest) -> dict:
    """Means with intervals of the contender's, the density's and the reference's values over seeds
    (``key``, ``density``, ``reference``), and the paired differences ``difference`` (contender -
    density) and ``minus_reference``."""
    return {
        key: mean_interval(own).as_dict(),
        "density": mean_interval(density).as_dict(),
        "difference": paired_difference(own, density).as_dict(),
        "reference": mean_interval(strongest).as_dict(),
        "minus_reference": paired_difference(own, strongest).as_dict(),
    }


def summarize(seeds: list[int], folds, scores: dict, key: str = "snn") -> tuple[dict, dict]:
    """Per seed the folds' averaged curve (paper) and its scores; over seeds the means, intervals and
    paired differences, against the naive event density and against "the reference" (the strongest
    no-learning detector of the eval settings), for every registered metric
    (:mod:`snn_cl.eval.registry`; the headline, peak F1, at the top level of each entry, every metric
    under ``by_metric``).  ``scores``: ``{seed: [FoldScore per fold]}``; ``key``: the contender's key
    prefix (``snn``, ``cnn_dvs``, ...).

    Returns ``(entries, seed_curves)``: the metrics' score entries (``<key>_peak_f1`` ... ``folds``)
    and ``{"SNN": [...], "event density": [...], "reference": [...]}``, each seed's averaged curve
    (``"SNN"`` is the contender's, whatever it is)."""
    from snn_cl.eval import average_curves
    from snn_cl.eval.registry import HEADLINE, metric_names, score_curve

    names = metric_names()
    first = scores[seeds[0]][0]
    specs, reference = list(first.references), first.reference
    with_refined = all(score.refined is not None for seed in seeds for score in scores[seed])
    seed_rows, own_means, refined_means = [], [], []
    ref_means = {spec: [] for spec in specs}
    for seed in seeds:
        own = [score.snn for score in scores[seed]]
        own_means.append(average_curves(own))
        refs = {spec: [score.references[spec] for score in scores[seed]] for spec in specs}
        for spec in specs:
            ref_means[spec].append(average_curves(refs[spec]))
        seed_rows.append(
            {
                "seed": seed,
                **score_curve(own_means[-1], key),
                **score_curve(ref_means["density"][-1], "density"),
                "reference": reference,
                **score_curve(ref_means[reference][-1], "reference"),
                **_of_references({spec: ref_means[spec][-1] for spec in specs}),
                **_per_fold(key, own),
                **_per_fold("density", refs["density"]),
                **_per_fold("reference", refs[reference]),
            }
        )
        if with_refined:
            refined = [score.refined for score in scores[seed]]
            refined_means.append(average_curves(refined))
            seed_rows[-1].update(score_curve(refined_means[-1], "refined"))
            seed_rows[-1].update(_per_fold("refined", refined))
    fold_rows = []
    for i, (learn_key, test_key) in enumerate(folds):
        row, by_metric = {"learn_sequence": str(learn_key), "test_sequence": str(test_key)}, {}
        for name in names:
            own_i, density_i, strong_i = (
                [r[f"{prefix}_{name}_per_fold"][i] for r in seed_rows] for prefix in (key, "density", "reference")
            )
            row.update({f"{key}_{name}": float(np.mean(own_i)), f"density_{name}": float(np.mean(density_i))})
            row[f"reference_{name}"] = float(np.mean(strong_i))
            by_metric[name] = _comparison(key, own_i, density_i, strong_i)
        headline = by_metric[HEADLINE]
        row.update({k: headline[k] for k in (key, "density", "difference", "minus_reference")})
        if len(names) > 1:
            row["by_metric"] = by_metric
        fold_rows.append(row)
    summaries = {}
    for name in names:
        own, density, strong = ([r[f"{p}_{name}"] for r in seed_rows] for p in (key, "density", "reference"))
        summaries[name] = _comparison(key, own, density, strong)
        summaries[name]["references"] = {
            spec: mean_interval([r[f"references_{name}"][spec] for r in seed_rows]).as_dict() for spec in specs
        }
    entries = {}
    # the 3-fold figure: per seed the score of the folds' averaged curve; here its mean over seeds
    for name in names:
        entries.update(
            {f"{key}_{name}": summaries[name][key]["mean"], f"density_{name}": summaries[name]["density"]["mean"]}
        )
    entries["reference"] = reference
    entries.update({f"reference_{name}": summaries[name]["reference"]["mean"] for name in names})
    entries["summary"] = dict(summaries[HEADLINE])
    for name in names:
        for prefix in (key, "density", "reference"):
            entries[f"{prefix}_{name}_per_fold"] = [r[f"{prefix}_{name}"] for r in fold_rows]
    if len(names) > 1:
        entries["by_metric"] = summaries
    entries["per_seed"], entries["folds"] = seed_rows, fold_rows
    curves = {"SNN": own_means, "event density": ref_means["density"], "reference": ref_means[reference]}
    curves.update({f"reference {spec}": ref_means[spec] for spec in specs if spec not in ("density", reference)})
    if with_refined:
        # the option beside the raw maps, never instead of them: refined - raw and refined - references
        for name in names:
            refined = [r[f"refined_{name}"] for r in seed_rows]
            block = {
                "refined": mean_interval(refined).as_dict(),
                f"minus_{key}": paired_difference(refined, [r[f"{key}_{name}"] for r in seed_rows]).as_dict(),
                "minus_density": paired_difference(refined, [r[f"density_{name}"] for r in seed_rows]).as_dict(),
                "minus_reference": paired_difference(refined, [r[f"reference_{name}"] for r in seed_rows]).as_dict(),
                "per_fold": [
                    mean_interval([r[f"refined_{name}_per_fold"][i] for r in seed_rows]).as_dict()
                    for i in range(len(fold_rows))
                ],
            }
            summaries[name]["refined"] = block
        entries["refined"] = summaries[HEADLINE]["refined"]
        curves["refined"] = refined_means
    if all(score.negatives is not None for seed in seeds for score in scores[seed]):
        entries["negatives"] = _negatives_summary(seeds, scores, own_means, ref_means, reference, key)
    return entries, curves


def _negatives_summary(seeds, scores: dict, own_means: list, ref_means: dict, reference: str, key: str) -> dict:
    """False alarms per frame on the recording without people, each detector at the d_th where its
    seed's averaged test curve peaks (the operating point of its reported peak F1): per seed the
    clusters over the folds' kept frames divided by their number; over seeds the means with
    intervals, and the contender's minus the density's and the reference's (paired by seed)."""
    rows = []
    for j, seed in enumerate(seeds):
        folds = [score.negatives for score in scores[seed]]
        frames = sum(n["frames"] for n in folds)

        def rate(curves, index):
            return float(sum(int(c.fp[index]) for c in curves) / frames)

        peak = own_means[j].peak_index
        row = {"seed": seed, "frames": frames, "threshold": float(own_means[j].thresholds[peak])}
        row[key] = rate([n["detector"] for n in folds], peak)
        row["references"], row["reference_thresholds"] = {}, {}
        for spec, means in ref_means.items():
            index = means[j].peak_index
            row["references"][spec] = rate([n["references"][spec] for n in folds], index)
            row["reference_thresholds"][spec] = float(means[j].thresholds[index])
        rows.append(row)
    own = [r[key] for r in rows]
    density = [r["references"]["density"] for r in rows]
    strongest = [r["references"][reference] for r in rows]
    first = [score.negatives for score in scores[seeds[0]]]
    return {
        "frames_per_fold": [n["frames"] for n in first],
        "frames_total_per_fold": [n["frames_total"] for n in first],
        key: mean_interval(own).as_dict(),
        "density": mean_interval(density).as_dict(),
        "reference": mean_interval(strongest).as_dict(),
        "references": {spec: mean_interval([r["references"][spec] for r in rows]).as_dict() for spec in ref_means},
        "minus_density": paired_difference(own, density).as_dict(),
        "minus_reference": paired_difference(own, strongest).as_dict(),
        "per_seed": rows,
    }


def _keep_other_report(out_dir: Path, results_key: str | None) -> None:
    """A ``metrics.json`` (with its ``pr.png``) of other results -- another configuration, other
    seeds, eval settings, code or data -- is kept aside before the new report is written."""
    from snn_cl._stored import StoredFileError, read_json_object

    if not (out_dir / "metrics.json").exists():
        return
    try:
        stored = read_json_object(out_dir / "metrics.json").get("results_key")
    except StoredFileError:
        stored = None
    if results_key is None or stored != results_key:
        keep_aside(
            out_dir, ["metrics.json", "pr.png"], stored, f"{out_dir / 'metrics.json'} reports other results", "report"
        )


def write_report(out_dir: Path, metrics: dict, seed_curves: dict, writer=None, detector_name: str = "SNN") -> dict:
    """The protocol's ``pr.png`` (seed-mean curves with 95 % bands over ``seed_curves``:
    ``{"SNN": [...], "event density": [...]}``, one averaged curve per seed), the TensorBoard means
    (with a ``writer``, then closed) and ``metrics.json``; returns ``metrics``."""
    from snn_cl.eval import average_curves
    from snn_cl.eval.plots import plot_seed_pr_curves
    from snn_cl.eval.references import reference_label

    _keep_other_report(out_dir, metrics.get("results_key"))
    n_folds = len(metrics["folds"])
    reference = metrics.get("reference", "density")
    refine = metrics.get("eval", {}).get("refine", "none")
    labels = {
        "SNN": detector_name,
        "refined": f"{detector_name}, eval.refine={refine} (beyond the paper)",
        "event density": "event density (no learning)",
        "reference": f"{reference_label(reference)} (the reference, no learning)",
    }
    for key in seed_curves:
        if key.startswith("reference "):
            labels[key] = f"{reference_label(key.split(' ', 1)[1])} (no learning)"
    shown = {k: v for k, v in seed_curves.items() if not (k == "reference" and reference == "density")}
    plot_seed_pr_curves(
        {labels.get(k, k): v for k, v in shown.items()},
        out_dir / "pr.png",
        title=f"{n_folds}-fold precision vs. recall, {len(metrics['seeds'])} seed(s)",
    )
    if writer is not None:
        from snn_cl.eval.registry import HEADLINE, contender_key, metric_names

        key, by_metric = contender_key(metrics), metrics.get("by_metric", {})
        _add_pr_curve(writer, f"mean/{key}", average_curves(seed_curves["SNN"]))
        _add_pr_curve(writer, "mean/density", average_curves(seed_curves["event density"]))
        _add_pr_curve(writer, "mean/reference", average_curves(seed_curves["reference"]))
        for name in metric_names():
            summary = metrics["summary"] if name == HEADLINE else by_metric.get(name)
            if summary is None:
                continue
            writer.add_scalar(f"mean/{key}_{name}", summary[key]["mean"], 0)
            writer.add_scalar(f"mean/density_{name}", summary["density"]["mean"], 0)
            writer.add_scalar(f"mean/reference_{name}", summary["reference"]["mean"], 0)
            writer.add_scalar(f"mean/{key}_minus_reference_{name}", summary["minus_reference"]["mean"], 0)
        if "refined" in seed_curves:
            _add_pr_curve(writer, "mean/refined", average_curves(seed_curves["refined"]))
            writer.add_scalar("mean/refined_peak_f1", metrics["refined"]["refined"]["mean"], 0)
        writer.close()
    with atomic_path(out_dir / "metrics.json") as tmp:
        tmp.write_text(json.dumps(metrics, indent=1, default=float))
    return metrics


class _Sequences:
    """The protocol's sequences, each built (when given as a callable) and digested once, when first needed."""

    def __init__(self, sequences: dict):
        self.given, self.built, self.digests = sequences, {}, {}

    def __getitem__(self, key):
        if key not in self.built:
            value = self.given[key]
            self.built[key] = value() if callable(value) else value
            self.digests[key] = self.built[key].content_digest()
        return self.built[key]


def run_protocol(
    sequences: dict,
    folds,
    make_detector: Callable[[int], ContinualDetector],
    out_dir,
    *,
    seeds=(0,),
    settings: EvalSettings = EvalSettings(),
    inputs: InputSettings | None = None,
    progress: bool = True,
    tensorboard: bool = True,
    checkpoint_every: int = 1000,
    log_every: int = 50,
    image_every: int = 1000,
    config: dict | None = None,
    baseline=None,
    train_keys=None,
    negatives=None,
    offline_from=None,
    **loose,
) -> dict:
    """Run every (seed, fold) and write the outputs listed in the module docstring; returns the metrics dict.

    Each (seed, fold) is :func:`run_fold` (learn and test, or reuse), :func:`score_fold` and
    :func:`write_fold_report`; then :func:`summarize` and :func:`write_report`.

    Args:
        sequences: ``{key: Sequence or zero-argument callable returning one}`` (callables are
            called once, when a fold first needs that sequence).
        folds: ``[(learn_key, test_key), ...]``.
        make_detector: ``make_detector(seed)`` builds a fresh learner initialised from ``seed``
            (a :class:`ContinualDetector`, or any :class:`~snn_cl.learn.contenders.Contender`);
            a callable of two parameters is called ``make_detector(seed, learn_sequence)`` with the
            fold's learning sequence (e.g. to size the network to its people).
        seeds: a list of seeds, or a count ``n`` for ``0 .. n - 1``.
        inputs: how every sequence becomes the network's input, and how many steps of it run
            (:class:`snn_cl.learn.InputSettings`; part of every fold's fingerprint).
        baseline: a :class:`snn_cl.baselines.BaselineConfig` to run the paper's CNN contrast instead
            of the SNN (:func:`run_baseline_fold`: trained offline on each fold's learning sequence,
            tested on its test sequence, scored the same way, beside the same reference);
            ``make_detector(seed)`` then only gives the reference's window (``window_steps``).
        train_keys: with a CNN, one key of ``sequences`` per fold: the sequence that fold's CNN
            trains on offline (a data set from elsewhere); None: each fold's learning sequence.
            With ``baseline.finetune`` the CNN is then fine-tuned on line over the fold's learning
            sequence.  The learner ignores it (it learns on the spot).
        negatives: a recording without people (a ``Sequence`` with oracle boxes, or a zero-argument
            callable returning one) at the test sequences' input size: each fold's stored detector
            and the references are run over it too, and ``metrics.json``'s ``negatives`` gives their
            false alarms per frame (in the frames where the oracle finds nobody) at each detector's
            peak threshold on the test folds.
        offline_from: with a CNN, a finished CNN run's folder whose offline trainings this run
            reuses (:class:`~snn_cl.learn.contenders.CNNContender`); each must carry the offline
            fingerprint of the fold that reuses it.

    Every contender's scores are stored under its own key (``metrics["detector"]``: ``snn``,
    ``cnn_dvs``, ...; ``<key>_peak_f1``, ``<key>_curve``), every registered metric beside the peak F1
    (:mod:`snn_cl.eval.registry`).
    """
    from snn_cl._locks import LOCK_NAME, FolderLock

    inputs = _input_settings("run_protocol", inputs, loose)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    # one process at a time in a run folder (a second is refused naming the first); released at exit
    with FolderLock(out_dir / LOCK_NAME, f"run folder {out_dir}"):
        _remove_dead_writers_files(out_dir)
        return _run_protocol(
            sequences, folds, make_detector, out_dir, seeds=seeds, settings=settings, inputs=inputs,
            progress=progress, tensorboard=tensorboard, checkpoint_every=checkpoint_every, log_every=log_every,
            image_every=image_every, config=config, baseline=baseline, train_keys=train_keys,
            negatives=negatives, offline_from=offline_from,
        )  # fmt: skip


def _remove_dead_writers_files(out_dir: Path) -> None:
    """The hidden temporary files (``.<name>.<pid>.<random>.tmp``, :func:`snn_cl._atomic.fresh_sibling`)
    that a process killed while writing left in the run folder's fold folders."""
    import re

    from snn_cl._locks import process_alive

    for path in [*out_dir.glob(".*.tmp*"), *out_dir.glob("seed*/fold*/.*.tmp*")]:
        found = re.match(r"^\..+\.(\d+)\.[0-9a-f]{12}\.", path.name)
        if found and path.is_file() and not process_alive(int(found[1])):
            path.unlink(missing_ok=True)


def _run_protocol(
    sequences, folds, make_detector, out_dir: Path, *, seeds, settings, inputs: InputSettings, progress,
    tensorboard, checkpoint_every, log_every, image_every, config, baseline, train_keys, negatives, offline_from,
) -> dict:  # fmt: skip
    from snn_cl.eval import average_curves
    from snn_cl.eval.registry import METRICS_FORMAT, metric_names

    seeds = seed_list(seeds)
    # make_detector(seed), or make_detector(seed, learn_sequence) to size a fold's network to its data
    takes_sequence = len(inspect.signature(make_detector).parameters) >= 2
    writer = None
    if tensorboard:
        require("tensorboard", "TensorBoard logging (tensorboard=true)")
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(log_dir=str(out_dir / "tb"))
    if train_keys is not None:
        train_keys = list(train_keys)
        if len(train_keys) != len(folds):
            raise ValueError(f"train_keys: expected one key per fold ({len(folds)}), got {len(train_keys)}")
        missing = [k for k in train_keys if k not in sequences]
        if missing:
            raise ValueError(f"train_keys: {missing[0]!r} is not a key of sequences")
    if offline_from is not None and not Path(offline_from).is_dir():
        raise ValueError(f"offline_from: {offline_from}: no such run folder")
    seqs = _Sequences(sequences)
    if negatives is not None:
        seqs.given = {**seqs.given, _NEGATIVES: negatives}
    runs, t0, fold_keys = [], time.perf_counter(), []
    scores = {seed: [] for seed in seeds}
    reference_cache = {}  # (test sequence digest, window) -> the references' curves (they learn nothing)
    contender = None
    for seed in seeds:
        for i, (learn_key, test_key) in enumerate(folds):
            tag = f"seed{seed}/fold{i}"
            fold_dir = out_dir / f"seed{seed}" / f"fold{i}"
            learn_seq, test_seq = seqs[learn_key], seqs[test_key]  # a sequence that cannot be read: no fold made
            fold_dir.mkdir(parents=True, exist_ok=True)
            made = make_detector(seed, learn_seq) if takes_sequence else make_detector(seed)
            contender = as_contender(made, seed, baseline, offline_from)
            made_by, offline = contender.made_by(), contender.offline_made_by()
            train_seq, offline_key = None, None
            if offline is not None:
                train_key = learn_key if train_keys is None else train_keys[i]
                train_seq = None if train_keys is None else seqs[train_key]
                # the offline training's own fingerprint, the same whatever is tested or fine-tuned after it
                offline_key = fold_fingerprints(offline, seqs.digests[train_key], "", inputs.to_dict())[0]
                if train_keys is not None:
                    made_by = {**made_by, "offline_training": offline_key}
            fingerprints = fold_fingerprints(made_by, seqs.digests[learn_key], seqs.digests[test_key], inputs.to_dict())
            fold = FoldRun(
                fold_dir, seed, learn_seq, test_seq, fingerprints, inputs, progress, writer, tag, checkpoint_every,
                log_every, image_every, train_seq, offline_key,
            )  # fmt: skip
            result, learn_row = run_contender_fold(contender, fold)
            fold_keys.append(fingerprints)
            ref_key = (seqs.digests[test_key], contender.window_steps)
            score = score_fold(result, settings, reference_cache.get(ref_key))
            reference_cache[ref_key] = score.references
            if negatives is not None:
                recording = seqs[_NEGATIVES]
                neg_result = _run_negatives(contender, fold, recording, seqs.digests[_NEGATIVES])
                neg_key = ("negatives", contender.window_steps)
                neg = negatives_curves(neg_result, settings, reference_cache.get(neg_key))
                reference_cache[neg_key] = neg["references"]
                score = replace(score, negatives=neg)
            scores[seed].append(score)
            runs.append(_run_row(seed, i, learn_key, test_key, result, learn_row, score, contender.key))
            network = contender.network()  # sized per fold when make_detector takes its sequence
            if network is not None:
                runs[-1]["network"] = network
            write_fold_report(
                fold_dir,
                tag,
                f"seed {seed}, fold {i}: learn {learn_key} -> test {test_key}",
                result,
                score,
                writer,
                detector_name=contender.label,
                key=contender.key,
                trained=contender.trained,
            )
            log.info(
                f"seed {seed}, fold {i} (learn {learn_key} -> test {test_key}): {_fold_line(runs[-1], contender, score, settings)}"
            )
    key, name = contender.key, contender.label
    entries, seed_curves = summarize(seeds, folds, scores, key)
    extra = {}
    if train_keys is not None and contender.offline_made_by() is not None:
        extra["train_sequences"] = [seqs[k].name for k in train_keys]
    if negatives is not None:
        extra["negatives_recording"] = seqs[_NEGATIVES].name
    metrics = {
        **entries,
        **extra,
        "runs": runs,
        # P and R of the seeds' averaged curves, averaged over seeds at each d_th
        f"{key}_curve": _curve_json(average_curves(seed_curves["SNN"])),
        "density_curve": _curve_json(average_curves(seed_curves["event density"])),
        "reference_curve": _curve_json(average_curves(seed_curves["reference"])),
        **({"refined_curve": _curve_json(average_curves(seed_curves["refined"]))} if "refined" in seed_curves else {}),
        "seeds": seeds,
        "eval": settings.__dict__,
        # what made these results (every fold's fingerprints, the scoring, the seeds): a report of
        # other results found in the folder is kept aside, not overwritten (write_report); "baseline"
        # is whether the contender is other than the learner (kept in that form: the same key as before)
        "results_key": _sha256_json(
            {
                "folds": fold_keys,
                "eval": settings.__dict__,
                "seeds": seeds,
                "baseline": key != "snn",
                **({"negatives": seqs.digests[_NEGATIVES]} if negatives is not None else {}),
            }
        ),
        "config": config or {},
        "detector": key,
        # the form of the keys: 2 = every contender's scores under its own key (snn_cl.eval.registry)
        "metrics_format": METRICS_FORMAT,
        "metric_names": metric_names(),
        "code_version": code_version(),
        "platform": platform_info(),
        "wall_s": time.perf_counter() - t0,
        "plots": {
            "pr": str(out_dir / "pr.png"),
            "montages": [
                str(out_dir / f"seed{s}" / f"fold{i}" / "montage.png") for s in seeds for i in range(len(folds))
            ],
        },
    }
    return write_report(out_dir, metrics, seed_curves, writer, detector_name=name)


def _fold_line(row: dict, contender, score: FoldScore, settings: EvalSettings) -> str:
    """A fold's scores as its log line: every registered metric of the contender, the event density
    and the reference (and the refined maps')."""
    from snn_cl.eval.registry import metrics

    parts = []
    for m in metrics():
        refined = f", refined ({settings.refine}) {row[f'refined_{m.name}']:.3f}" if score.refined else ""
        parts.append(
            f"{m.label} {contender.label} {row[f'{contender.key}_{m.name}']:.3f}, event density "
            f"{row[f'density_{m.name}']:.3f}, reference ({score.reference}) {row[f'reference_{m.name}']:.3f}{refined}"
        )
    return "; ".join(parts)
