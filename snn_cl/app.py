"""The main job's application: the Hydra config checked and turned into objects, then run.

The command is ``snn-cl-run`` (also ``python -m snn_cl``), :mod:`snn_cl.cli.run`; this module is what
it runs, usable without Hydra's command line.  It turns the config groups into objects and runs the paper's protocol
(:func:`snn_cl.learn.protocol.run_protocol`): for each learner seed (``seeds``) and each fold, a fresh
continual learner learns once over one sequence with on-line oracle labels and is tested on another;
the SNN's attention maps and the event-density reference are scored by threshold + DBSCAN, and the
figures are reported as means over seeds with 95 % intervals. Groups: ``data`` (vtest_drone,
vtest_drone_tune, vtest_drone_long, vtest_drone_long_tune, synthetic, synthetic_paper, recording),
``model`` (the SNN and readout sizes), ``learner`` (the continual rules and their strengths),
``oracle`` (the labeller), ``eval`` (post-processing and matching). The groups are structured configs, one dataclass each (:mod:`snn_cl.config`), so Hydra
refuses a key they do not have while it composes the config; every value is then checked before any
work against one constraint table read off those dataclasses (the library's own for the learner and
the scorer); a bad one ends the app with one line naming its key (exit status 2).
"""

from __future__ import annotations

import importlib.resources
import logging
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from snn_cl._optional import require
from snn_cl._validation import check_value
from snn_cl.config import (
    APP_CONSTRAINTS,
    LEARNER_KEYS,
    build_baseline_config,
    build_eval_settings,
    build_learner_config,
    unknown_key_message,
    unknown_keys,
)
from snn_cl.eval.stats import interval_text
from snn_cl.events.types import SensorSize
from snn_cl.learn.protocol import seed_list

_omegaconf = require("omegaconf", "snn_cl.app (the main job)")
DictConfig, OmegaConf = _omegaconf.DictConfig, _omegaconf.OmegaConf
log = logging.getLogger(__name__)

#: the main job's configs: the package data ``snn_cl.configs`` (the repository's top-level ``configs/``
#: folder, mapped into the package by pyproject.toml), a real folder in a wheel and an editable install
CONFIG_DIR = Path(str(importlib.resources.files("snn_cl.configs")))


class ConfigError(ValueError):
    """A config value that cannot work; the message names its key."""


def _input_size(data: DictConfig) -> tuple[int, int] | None:
    """(H, W) of the network input for data whose sensor is known without reading it."""
    factor = int(data.downsample)
    if data.kind == "vtest_drone":
        from snn_cl.data import VtestDroneParams

        sensor = VtestDroneParams().sensor_size
    elif data.kind == "synthetic":
        from snn_cl.data.synthetic import SyntheticParams

        p = SyntheticParams()
        sensor = SensorSize(p.sensor_width, p.sensor_height)
    else:
        return None
    return sensor.height // factor, sensor.width // factor


def _sequence_input_size(sequence, data: DictConfig) -> tuple[int, int]:
    """(H, W) of the network input for a sequence already read (recordings: any sensor)."""
    factor = int(data.downsample)
    return sequence.sensor_size.height // factor, sequence.sensor_size.width // factor


def learner_config(cfg: DictConfig, input_size: tuple[int, int], seed: int = 0):
    """The :class:`~snn_cl.learn.LearnerConfig` of a run for ``seed``, from its ``model`` and
    ``learner`` sections (:func:`snn_cl.config.build_learner_config`; ``cfg`` may also be a stored
    ``metrics.json`` config); a bad value raises :class:`ConfigError` naming its key."""
    height, width = int(input_size[0]), int(input_size[1])
    kernel_key = next(key for key, name in LEARNER_KEYS.items() if name == "kernel_size")
    kernel_size = OmegaConf.select(cfg, kernel_key)
    if kernel_size > min(height, width):
        raise ConfigError(
            f"config key {kernel_key}: expected at most the input's smaller side "
            f"({height}x{width} after data.downsample), got {kernel_size}"
        )
    try:
        return build_learner_config(
            cfg.model, cfg.learner, height=height, width=width, dt=int(cfg.data.dt_us) / 1e6, seed=seed
        )
    except ValueError as exc:  # every single value was checked by its key: this is a bug, not a typo
        raise ConfigError(f"config: {exc}") from None


def check_config(cfg: DictConfig) -> None:
    """Refuse, before any work, values that cannot work (naming the key): a key the schema does not
    have (:mod:`snn_cl.config`; ``+learner.lamda_u=0.1`` gets past Hydra), a value the config leaves
    out (``???``), each value against its constraint (:data:`snn_cl.config.APP_CONSTRAINTS`: the
    library's own for the learner and the scorer), then the values that depend on each other."""
    unknown = unknown_keys(cfg)
    if unknown:
        raise ConfigError(unknown_key_message(*unknown[0]))
    missing = sorted(OmegaConf.missing_keys(cfg))
    if missing:
        raise ConfigError(f"config key {missing[0]}: expected a value, the config leaves it out (???)")
    for key, constraint in APP_CONSTRAINTS.items():
        parent, _, leaf = key.rpartition(".")
        node = OmegaConf.select(cfg, parent) if parent else cfg
        if node is None or leaf not in node:
            continue  # a key of another data kind
        try:
            check_value(f"config key {key}", node[leaf], constraint)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
    data = cfg.data
    sequences = list(data.sequences)
    if not sequences:
        raise ConfigError("config key data.sequences: expected at least one sequence")
    for i, fold in enumerate(data.folds):
        if len(fold) != 2 or any(
            isinstance(k, bool) or not isinstance(k, int) or not 0 <= k < len(sequences) for k in fold
        ):
            raise ConfigError(
                f"config key data.folds[{i}]: expected [learn, test] indices into data.sequences "
                f"(0..{len(sequences) - 1}), got {list(fold)!r}"
            )
    if data.kind == "vtest_drone":
        if any(s not in (0, 1, 2) for s in sequences):
            raise ConfigError(f"config key data.sequences: vtest-drone has sequences 0, 1, 2, got {sequences!r}")
        trajectories = data.get("trajectory_seeds")
        if trajectories is not None and len(trajectories) != len(sequences):
            raise ConfigError(
                f"config key data.trajectory_seeds: expected one seed per entry of data.sequences "
                f"({len(sequences)}; an entry may be a list of seeds, flights joined into one sequence), "
                f"got {_plain(trajectories)!r}"
            )
    size = _input_size(data)
    if size is not None:
        learner_config(cfg, size)


def _plain(node) -> dict:
    return OmegaConf.to_container(node, resolve=True)


def make_oracle_from_config(oracle: DictConfig):
    """The oracle of the ``oracle`` config group (:func:`snn_cl.pipeline.make_oracle_from_choice`)."""
    from snn_cl.pipeline import make_oracle_from_choice

    return make_oracle_from_choice(_plain(oracle))


def sequence_loaders(cfg: DictConfig) -> dict:
    """``{index: callable}`` building (or loading from the caches) each sequence of ``data.sequences``,
    labelled by the configured oracle (:func:`snn_cl.pipeline.sequence_loaders`)."""
    from snn_cl.pipeline import sequence_loaders as pipeline_loaders

    return pipeline_loaders(_plain(cfg.data), _plain(cfg.oracle), progress=bool(cfg.progress))


def prepare_sequences(cfg: DictConfig, loaders: dict) -> dict:
    """The sequences of ``loaders`` built and labelled in ``cfg.prepare_workers`` processes at once
    (:func:`snn_cl.pipeline.prepare_sequences`); ``prepare_workers: 1`` keeps the lazy loaders."""
    from snn_cl.pipeline import prepare_sequences as pipeline_prepare

    return pipeline_prepare(
        _plain(cfg.data), _plain(cfg.oracle), loaders, int(cfg.prepare_workers), progress=bool(cfg.progress)
    )


class StoredFold(NamedTuple):
    """One (seed, fold) of a finished run, rebuilt to be tested again (:func:`stored_folds`)."""

    seed: int
    fold: int
    learned_on: int  # index into data.sequences
    tested_on: int
    detector: object  # the ContinualDetector, its learned state loaded from the fold's checkpoint
    sequence: object  # the Sequence data.sequences[tested_on], labelled by the run's oracle
    inputs: dict  # the keyword arguments the run gave snn_cl.learn.loop.test_sequence


def stored_folds(run: Path, metrics: dict, *, seeds=None, every_sequence: bool = False, **test_time):
    """Each (seed, fold) of a finished ``snn-cl-run`` folder as a :class:`StoredFold`, ready to be
    tested again.

    ``metrics`` is the folder's ``metrics.json``; ``seeds``: only these of its seeds (default: all).
    Each fold's learner is rebuilt from its ``checkpoint.pt`` (``test_time``: learner fields that act at
    test time, e.g. ``scaler_adapts_in_eval``), sized as the run sized it, and comes with its test
    sequence (each sequence is built or read from the caches once) and the run's own test-time
    arguments. ``every_sequence``: one item for each sequence of the run instead, its own learning
    sequence included (a fresh learner for each: is a weak fold the learner's or the test sequence's?).
    """
    from snn_cl.learn import ContinualDetector

    cfg = OmegaConf.create(metrics["config"])
    cfg.progress = False
    loaders = sequence_loaders(cfg)
    inputs = {
        "downsample": int(cfg.data.downsample),
        "dt_us": int(cfg.data.dt_us),
        "label_source": str(cfg.eval.label_source),
        "progress": False,
        "max_steps": cfg.max_steps,
    }
    sequences = {}

    def sequence(key: int):
        if key not in sequences:
            sequences[key] = loaders[key]()
        return sequences[key]

    size = _input_size(cfg.data)
    if size is None:  # recordings: sized, as the run was, from its first sequence once it is read
        size = _sequence_input_size(sequence(0), cfg.data)
    for seed_row in metrics["per_seed"]:
        seed = seed_row["seed"]
        if seeds is not None and seed not in seeds:
            continue
        config = learner_config(cfg, size, seed)
        for fold, (learn_key, test_key) in enumerate(cfg.data.folds):
            checkpoint = run / f"seed{seed}" / f"fold{fold}" / "checkpoint.pt"
            for key in sorted(loaders) if every_sequence else [test_key]:
                detector = ContinualDetector(config, **test_time)
                detector.load_checkpoint_state(torch.load(checkpoint, weights_only=False)["detector"])
                yield StoredFold(seed, fold, int(learn_key), int(key), detector, sequence(key), dict(inputs))


def run(cfg: DictConfig, out_dir: Path) -> dict:
    """Run the configured protocol, writing into ``out_dir``; returns the metrics dict."""
    from dataclasses import replace

    from snn_cl.learn import ContinualDetector, run_protocol

    check_config(cfg)
    if cfg.get("threads"):
        from snn_cl.runtime import set_threads

        set_threads(int(cfg.threads))  # torch's threads and numpy's / scikit-learn's pools (threadpoolctl)
    if bool(cfg.model.get("fused", False)) or bool(cfg.model.get("sparse_kernels", False)):
        # the first run on a machine compiles the C++ kernels (~30-40 s): do it while the first
        # sequence is built and labelled instead of at the first learning step
        from snn_cl.nn import backend

        backend.prebuild()
    loaders = prepare_sequences(cfg, sequence_loaders(cfg))
    size = _input_size(cfg.data)
    if size is None:  # recordings: the sensor is known once the first one is read
        first = loaders[0]()
        loaders[0] = lambda seq=first: seq
        size = _sequence_input_size(first, cfg.data)
    learner = learner_config(cfg, size)
    settings = build_eval_settings(cfg.eval)
    person = cfg.model.get("person_size")
    if person is None:

        def make_detector(seed):
            return ContinualDetector(replace(learner, seed=seed))
    else:

        def make_detector(seed, learn_sequence):
            from snn_cl.labels.scale import network_for_people

            width, height = _person_size(learn_sequence, cfg, size) if person == "auto" else (float(v) for v in person)
            sizes = network_for_people(width, height, size)
            log.info(f"{learn_sequence.name}: people {width:.1f} x {height:.1f} px -> model sizes {sizes}")
            return ContinualDetector(replace(learner, seed=seed, **sizes))

    return run_protocol(
        loaders,
        [tuple(f) for f in cfg.data.folds],
        make_detector,
        out_dir,
        seeds=seed_list(cfg.seeds),
        settings=settings,
        downsample=int(cfg.data.downsample),
        dt_us=int(cfg.data.dt_us),
        label_source=str(cfg.eval.label_source),
        progress=bool(cfg.progress),
        tensorboard=bool(cfg.tensorboard),
        checkpoint_every=int(cfg.checkpoint_every),
        max_steps=cfg.max_steps,
        log_every=int(cfg.log_every),
        image_every=int(cfg.image_every),
        config=OmegaConf.to_container(cfg, resolve=True),
        baseline=build_baseline_config(cfg.get("baseline")),
    )


def _person_size(sequence, cfg: DictConfig, input_size) -> tuple[float, float]:
    """The median person box of ``sequence``'s labels (``eval.label_source``) in network-input pixels."""
    from snn_cl.labels.scale import person_size

    source = str(cfg.eval.label_source)
    if source == "auto":
        source = "oracle" if getattr(sequence, "oracle_boxes", None) is not None else "ground_truth"
    sx, sy = input_size[1] / sequence.sensor_size.width, input_size[0] / sequence.sensor_size.height
    boxes = [
        np.asarray(b, np.float64).reshape(-1, np.shape(b)[1] if np.size(b) else 4)[:, :4]
        for b in sequence.label_boxes(source)
    ]
    try:
        return person_size([b * np.array([sx, sy, sx, sy]) for b in boxes])
    except ValueError:
        raise ConfigError(
            f"config key model.person_size: auto needs person boxes, and {sequence.name} has none "
            "(give [width, height] in pixels, or null and the sizes)"
        ) from None


def summary_lines(metrics: dict) -> list[str]:
    """What the main job prints: peak F1 per fold and of the 3-fold averaged curve for the detector,
    the reference (the strongest no-learning detector) and the naive event density, as means over
    seeds with 95 % intervals (Student t), the paired differences, the other references, the plots."""
    from snn_cl.eval.references import reference_label

    n = len(metrics["seeds"])
    over = (
        f"mean of {n} seeds [95 % interval]"
        if n > 1
        else f"seed {metrics['seeds'][0]}; one seed gives no interval, seeds=10 for means with intervals"
    )
    name = {"snn": "SNN", "cnn_rgb": "CNN-RGB", "cnn_dvs": "CNN-DVS"}.get(metrics.get("detector", "snn"), "SNN")
    summary = metrics["summary"]
    reference = metrics.get("reference", "density")
    lines = [f"peak F1 ({over}); the reference: {reference_label(reference)}, no learning"]
    for i, row in enumerate(metrics["folds"]):
        strong = f", reference {row['reference_peak_f1']:.3f}" if "reference_peak_f1" in row and n == 1 else ""
        if "minus_reference" in row and n > 1:
            strong = f", {name} - reference (paired) {interval_text(row['minus_reference'])}"
        lines.append(
            f"fold {i}: learn {row['learn_sequence']} -> test {row['test_sequence']}: {name} "
            f"{interval_text(row['snn'])}, event density {interval_text(row['density'])}{strong}"
        )
    n_folds = len(metrics["folds"])
    curve = f"{n_folds}-fold averaged PR curve" if n_folds > 1 else "the fold's PR curve"
    if "reference" in summary:
        lines.append(
            f"{curve}: {name} {interval_text(summary['snn'])}, reference {interval_text(summary['reference'])}, "
            f"{name} - reference (paired) {interval_text(summary['minus_reference'])}"
        )
        lines.append(
            f"{curve}: event density {interval_text(summary['density'])}, {name} - event density (paired) "
            f"{interval_text(summary['difference'])}"
        )
    else:  # a run scored before the references were
        lines.append(
            f"{curve}: {name} {interval_text(summary['snn'])}, event density {interval_text(summary['density'])}, "
            f"{name} - event density (paired) {interval_text(summary['difference'])}"
        )
    others = {k: v for k, v in summary.get("references", {}).items() if k not in ("density", reference)}
    if others:
        lines.append(
            "other references (no learning): " + ", ".join(f"{k} {interval_text(v)}" for k, v in others.items())
        )
    if "refined" in metrics:
        refined = metrics["refined"]
        option = metrics.get("eval", {}).get("refine", "events")
        against = refined.get("minus_reference", refined["minus_density"])
        lines.append(
            f"refined (eval.refine={option}, beyond the paper): {interval_text(refined['refined'])}; "
            f"refined - {name} (paired) {interval_text(refined['minus_snn'])}, refined - reference (paired) "
            f"{interval_text(against)}"
        )
    lines.append(f"PR plot: {metrics['plots']['pr']}")
    montages = metrics["plots"]["montages"]
    lines.extend(f"montage: {m}" for m in montages[:3])
    if len(montages) > 3:
        lines.append(f"... and {len(montages) - 3} more montages (one per seed and fold)")
    return lines
