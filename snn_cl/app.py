"""The main job's application: the Hydra config checked and turned into objects, then run.

The command is ``snn-cl-run`` (also ``python -m snn_cl``), :mod:`snn_cl.cli.run`; this module is what
it runs, usable without Hydra's command line.  It turns the config groups into objects and runs the paper's protocol
(:func:`snn_cl.learn.protocol.run_protocol`): for each learner seed (``seeds``) and each fold, a fresh
continual learner learns once over one sequence with on-line oracle labels and is tested on another;
the SNN's attention maps and the event-density reference are scored by threshold + DBSCAN, and the
figures are reported as means over seeds with 95 % intervals. Groups: ``data`` (vtest_drone,
vtest_drone_tune, vtest_drone_long, vtest_drone_long_tune, synthetic, synthetic_paper, recording),
``model`` (the SNN and readout sizes), ``learner`` (the continual rules and their strengths),
``oracle`` (the labeller), ``eval`` (post-processing and matching), ``baseline`` (the SNN or a CNN
contrast) and ``train_data`` (the CNN's offline training set when it comes from elsewhere); the run
setting ``negatives`` adds a recording without people, on which every fold's detector's false alarms
are counted. The groups are structured configs, one dataclass each (:mod:`snn_cl.config`), so Hydra
refuses a key they do not have while it composes the config; every value is then checked before any
work against one constraint table read off those dataclasses (the library's own for the learner and
the scorer); a bad one ends the app with one line naming its key (exit status 2).  The checks return
the run's :class:`RunPlan` (:func:`plan_run`), built once from the checked values: the learner's
fields, the :class:`~snn_cl.learn.InputSettings`, the scorer's and the CNN's settings, folds, seeds
and run settings; the run is composed from the plan alone.
"""

from __future__ import annotations

import importlib.resources
import logging
from dataclasses import dataclass, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np

from snn_cl._optional import require
from snn_cl._validation import check_value
from snn_cl.config import (
    APP_CONSTRAINTS,
    LEARNER_KEYS,
    build_baseline_config,
    build_eval_settings,
    learner_values,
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
    ``learner`` sections (``cfg`` may also be a stored ``metrics.json`` config); a bad value raises
    :class:`ConfigError` naming its key."""
    return _sized_learner(learner_values(cfg.model, cfg.learner), input_size, int(cfg.data.dt_us) / 1e6, seed)


def _sized_learner(values: dict, input_size: tuple[int, int], dt: float, seed: int = 0):
    """``LearnerConfig(**values)`` for an input of ``input_size`` (H, W), step ``dt`` and ``seed``."""
    from snn_cl.learn import LearnerConfig

    height, width = int(input_size[0]), int(input_size[1])
    kernel_key = next(key for key, name in LEARNER_KEYS.items() if name == "kernel_size")
    if values["kernel_size"] > min(height, width):
        raise ConfigError(
            f"config key {kernel_key}: expected at most the input's smaller side "
            f"({height}x{width} after data.downsample), got {values['kernel_size']}"
        )
    try:
        return LearnerConfig(**values, seed=int(seed), dt=float(dt), height=height, width=width)
    except ValueError as exc:  # every single value was checked by its key: this is a bug, not a typo
        raise ConfigError(f"config: {exc}") from None


@dataclass(frozen=True)
class RunPlan:
    """What one run of the main job does, built from its config in one place (:func:`plan_run`),
    after every value is checked; the app composes these parts and reads the config no more."""

    config: dict  # the composed config, resolved: metrics.json's "config"
    data: dict  # the data section, plain: what builds (or reads) the sequences
    oracle: dict  # the oracle section, plain: what labels them
    folds: list  # [(learn, test), ...]: indices into data["sequences"]
    seeds: list  # the learner seeds
    inputs: object  # snn_cl.learn.InputSettings: how a sequence becomes the input, and its step limit
    learner: dict  # the LearnerConfig fields the model and learner sections set
    person_size: object  # model.person_size: None, "auto" or [width, height] in network-input pixels
    settings: object  # snn_cl.eval.EvalSettings
    baseline: object  # snn_cl.baselines.BaselineConfig, or None: the SNN is the detector under test
    input_size: tuple[int, int] | None  # (H, W) of the network input; None for recordings until one is read
    threads: int | None
    prepare_workers: int
    progress: bool
    tensorboard: bool
    log_every: int
    image_every: int
    checkpoint_every: int
    # the CNN's offline training set from elsewhere: {"data": ..., "oracle": ...} (None: each fold's
    # learning sequence), a recording without people to count false alarms on (a path or an asset
    # name, None: none) and a finished CNN run whose offline trainings are reused (None: train them)
    train_data: dict | None = None
    negatives: str | None = None
    offline_from: str | None = None

    def learner_config(self, input_size: tuple[int, int] | None = None, seed: int = 0):
        """The run's :class:`~snn_cl.learn.LearnerConfig` for ``seed``, sized to ``input_size``
        (default: the plan's own, known before any sequence is read except for recordings)."""
        return _sized_learner(self.learner, input_size or self.input_size, self.inputs.dt, seed)


def input_settings(cfg: DictConfig):
    """The run's :class:`~snn_cl.learn.InputSettings` (``data.downsample``, ``data.dt_us``,
    ``eval.label_source``, ``max_steps``)."""
    from snn_cl.learn import InputSettings

    return InputSettings(
        downsample=int(cfg.data.downsample),
        dt_us=int(cfg.data.dt_us),
        label_source=str(cfg.eval.label_source),
        max_steps=None if cfg.max_steps is None else int(cfg.max_steps),
    )


def plan_run(cfg: DictConfig) -> RunPlan:
    """Check the config (:func:`check_config`) and build the run's :class:`RunPlan` from it."""
    return check_config(cfg)


def check_config(cfg: DictConfig) -> RunPlan:
    """Refuse, before any work, values that cannot work (naming the key): a key the schema does not
    have (:mod:`snn_cl.config`; ``+learner.lamda_u=0.1`` gets past Hydra), a value the config leaves
    out (``???``), each value against its constraint (:data:`snn_cl.config.APP_CONSTRAINTS`: the
    library's own for the learner and the scorer), then the values that depend on each other; returns
    the run's :class:`RunPlan`, built once from the checked values."""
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
    _check_data(cfg.data, cfg.oracle, "data", "oracle")
    train = cfg.get("train_data")
    if train is not None:
        _check_data(train.data, train.oracle, "train_data.data", "train_data.oracle")
        if len(train.data.folds) != len(cfg.data.folds):
            raise ConfigError(
                f"config key train_data.data.folds: expected as many folds as data.folds ({len(cfg.data.folds)}: "
                f"fold i's CNN trains on train_data's fold i), got {len(train.data.folds)}"
            )
        if int(train.data.downsample) != int(cfg.data.downsample):
            raise ConfigError(
                f"config key train_data.data.downsample: expected data.downsample ({cfg.data.downsample}: the "
                f"CNN sees both at one input scale), got {train.data.downsample}"
            )
    if cfg.get("negatives") is not None:
        _negatives_path(cfg.negatives)
    offline_from = cfg.baseline.get("offline_from")
    if offline_from is not None:
        if not cfg.baseline.get("cnn"):
            raise ConfigError(
                "config key baseline.offline_from: expected null with baseline=none (the SNN learns on the spot; "
                "a CNN baseline reuses offline trainings)"
            )
        if not Path(str(offline_from)).expanduser().is_dir():
            raise ConfigError(
                f"config key baseline.offline_from: expected a finished CNN run's folder, got {offline_from!r}: no such folder"
            )
    size = _input_size(cfg.data)
    if size is not None:
        _check_input_size(size, cfg.data.downsample)
    plan = _build_plan(cfg, size)
    if size is not None:
        check_learner_fits(plan.learner_config(), size)
    return plan


def _check_data(data: DictConfig, oracle: DictConfig, key: str, oracle_key: str) -> None:
    """The values of a data section that depend on each other, and its oracle's form (``key``,
    ``oracle_key``: where they are in the config, ``data`` and ``oracle`` or ``train_data.data`` and
    ``train_data.oracle``)."""
    sequences = _check_sequences(data, key)
    _check_folds(data, len(sequences), key)
    if data.kind == "vtest_drone":
        trajectories = data.get("trajectory_seeds")
        if trajectories is not None and len(trajectories) != len(sequences):
            raise ConfigError(
                f"config key {key}.trajectory_seeds: expected one seed per entry of {key}.sequences "
                f"({len(sequences)}; an entry may be a list of seeds, flights joined into one sequence), "
                f"got {_plain(trajectories)!r}"
            )
    _check_oracle_choice(oracle, oracle_key)
    if data.kind in ("vtest_drone", "synthetic"):
        _check_writable_folder(f"{key}.cache_dir", data.get("cache_dir"))
    else:
        _check_recordings(sequences, key)


def _build_plan(cfg: DictConfig, input_size) -> RunPlan:
    """The :class:`RunPlan` of a checked config."""
    return RunPlan(
        config=OmegaConf.to_container(cfg, resolve=True),
        data=_plain(cfg.data),
        oracle=_plain(cfg.oracle),
        folds=[tuple(f) for f in _plain(cfg.data.folds)],
        seeds=seed_list(_plain_value(cfg.seeds)),
        inputs=input_settings(cfg),
        learner=learner_values(cfg.model, cfg.learner),
        person_size=_plain_value(cfg.model.get("person_size")),
        settings=build_eval_settings(cfg.eval),
        baseline=build_baseline_config(cfg.get("baseline")),
        input_size=input_size,
        threads=None if cfg.get("threads") is None else int(cfg.threads),
        prepare_workers=int(cfg.prepare_workers),
        progress=bool(cfg.progress),
        tensorboard=bool(cfg.tensorboard),
        log_every=int(cfg.log_every),
        image_every=int(cfg.image_every),
        checkpoint_every=int(cfg.checkpoint_every),
        train_data=None if cfg.get("train_data") is None else _plain(cfg.train_data),
        negatives=None if cfg.get("negatives") is None else str(cfg.negatives),
        offline_from=None
        if cfg.baseline.get("offline_from") is None
        else str(Path(str(cfg.baseline.offline_from)).expanduser()),
    )


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _check_sequences(data, key: str = "data") -> list:
    """``data.sequences`` as a plain list, each entry what its data kind reads: a scene seed
    (synthetic), a third of the clip (vtest-drone) or a path (recordings)."""
    sequences = data.sequences
    if not OmegaConf.is_list(sequences):
        raise ConfigError(f"config key {key}.sequences: expected a list, got {_plain_value(sequences)!r}")
    sequences = _plain(sequences)
    if not sequences:
        raise ConfigError(f"config key {key}.sequences: expected at least one sequence, got []")
    kind = data.kind
    for i, item in enumerate(sequences):
        if kind == "synthetic" and not (_is_int(item) and item >= 0):
            raise ConfigError(f"config key {key}.sequences[{i}]: expected a scene seed (an integer >= 0), got {item!r}")
        if kind == "vtest_drone" and not (_is_int(item) and item in (0, 1, 2)):
            raise ConfigError(f"config key {key}.sequences[{i}]: vtest-drone has sequences 0, 1, 2, got {item!r}")
        if kind == "recording" and not (isinstance(item, str) and item.strip()):
            raise ConfigError(f"config key {key}.sequences[{i}]: expected the path of a recording, got {item!r}")
    return sequences


def _check_folds(data, n_sequences: int, key: str = "data") -> None:
    folds = data.folds
    if not OmegaConf.is_list(folds):
        raise ConfigError(
            f"config key {key}.folds: expected a list of [learn, test] pairs, got {_plain_value(folds)!r}"
        )
    if len(folds) == 0:
        raise ConfigError(f"config key {key}.folds: expected at least one [learn, test] pair, got []")
    for i, fold in enumerate(_plain(folds)):
        if not (isinstance(fold, list) and len(fold) == 2 and all(_is_int(k) and 0 <= k < n_sequences for k in fold)):
            raise ConfigError(
                f"config key {key}.folds[{i}]: expected [learn, test] indices into {key}.sequences "
                f"(0..{n_sequences - 1}), got {fold!r}"
            )


def _plain_value(node):
    return OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else node


def _check_oracle_choice(oracle, key: str = "oracle") -> None:
    """The form of ``oracle.params`` and ``oracle.tile`` (the oracle itself is built, and so
    checked whole, by :func:`check_oracle`)."""
    from snn_cl.labels.registry import _tile_params

    params = oracle.get("params")
    if params is not None and not OmegaConf.is_dict(params):
        raise ConfigError(f"config key {key}.params: expected a mapping of the oracle's arguments, got {params!r}")
    try:
        _tile_params(_plain_value(oracle.get("tile")))
    except ValueError as exc:
        raise ConfigError(f"config key {key}.tile: {exc}") from None


def check_oracle(cfg: DictConfig):
    """Build the configured oracle once (its files found and verified, its arguments checked by its
    own constructor) and return it; what it refuses ends the app naming ``oracle.params`` or
    ``oracle.tile``."""
    from snn_cl.assets import AssetError
    from snn_cl.labels.registry import _tile_params, make_oracle

    choice = _plain(cfg.oracle)
    key = "oracle.params"
    try:
        oracle = make_oracle(str(choice["name"]), **dict(choice.get("params") or {}))
        tiling = _tile_params(choice.get("tile"))
        if tiling is not None:
            from snn_cl.labels.tiling import TiledOracle

            key = "oracle.tile"
            oracle = TiledOracle(oracle, **tiling)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"config key {key}: {' '.join(str(exc).split())}") from None
    except AssetError as exc:
        raise ConfigError(f"config key oracle.name ({choice['name']}): {str(exc).splitlines()[0]}") from None
    return oracle


def _check_writable_folder(key: str, folder) -> None:
    """A folder that exists (or can be made) and can be written into: the sequence and label caches."""
    import tempfile

    from snn_cl.data.sequence import default_cache_dir

    where = Path(folder).expanduser() if folder is not None else default_cache_dir()
    named = f"config key {key}" if folder is not None else f"config key {key} (null: the default cache {where})"
    try:
        where.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=where):
            pass
    except OSError as exc:
        what = "is a file, not a folder" if where.is_file() else f"cannot be written into ({exc.strerror or exc})"
        raise ConfigError(f"{named}: {where} {what}") from None


def _check_recordings(paths: list, key: str = "data") -> None:
    """Each recording exists and starts as one: a saved sequence folder with its header, or a
    non-empty event file whose first block reads (the rest is read, and checked, when it is loaded)."""
    from snn_cl.data.sequence import read_header
    from snn_cl.events import EventFileError, iter_events

    for i, item in enumerate(paths):
        path = Path(item).expanduser()
        try:
            if path.is_dir():
                read_header(path)
                continue
            if not path.exists():
                raise EventFileError(path, "no such file or folder")
            if path.stat().st_size == 0:
                raise EventFileError(path, "empty file")
            next(iter(iter_events(path, chunk_events=1 << 12)), None)
        except EventFileError as exc:
            raise ConfigError(f"config key {key}.sequences[{i}]: {exc}") from None


def _check_input_size(size: tuple[int, int], downsample) -> None:
    """The network input left by ``data.downsample``: at least 2 x 2 pixels."""
    if min(size) < 2:
        raise ConfigError(
            f"config key data.downsample: expected a factor that leaves the network an input of at least "
            f"2x2 pixels, got {downsample} ({size[0]}x{size[1]} pixels)"
        )


def check_learner_fits(learner, input_size: tuple[int, int]) -> None:
    """Values that each pass their own check but not together, or not on this machine: the patch
    grid (``model.stride``, ``model.kernel_size``) must have at least 2 cells on each side, the
    readout kernel must see no more than the whole grid, and the learner must fit in the memory the
    machine has free (the estimate of :func:`snn_cl.learn.detector.memory_estimate`)."""
    from snn_cl.learn.detector import memory_estimate
    from snn_cl.runtime import available_memory_bytes

    height, width = input_size
    rows, columns = learner.grid
    if min(rows, columns) < 2:
        room = min(height, width) - learner.kernel_size  # the largest stride that leaves 2 cells a side
        if room < 1:
            raise ConfigError(
                f"config key model.kernel_size: expected at most {min(height, width) - 1} so that the "
                f"{height}x{width} input (after data.downsample) gives at least 2x2 cells, got {learner.kernel_size}"
            )
        raise ConfigError(
            f"config key model.stride: expected at most {room} so that the {height}x{width} input "
            f"(after data.downsample) gives at least 2x2 cells with model.kernel_size={learner.kernel_size}, "
            f"got {learner.stride} ({rows}x{columns} cells)"
        )
    from snn_cl.nn.readout import kernel_shape

    kernel_height, kernel_width = kernel_shape("model.readout_kernel", learner.readout_kernel)
    if kernel_height > 2 * rows - 1 or kernel_width > 2 * columns - 1:
        raise ConfigError(
            f"config key model.readout_kernel: expected at most [{2 * rows - 1}, {2 * columns - 1}] (beyond that "
            f"the kernel sees only the zero padding around the {rows}x{columns} cell grid), got {learner.readout_kernel}"
        )
    parts = memory_estimate(learner)
    free = available_memory_bytes()
    if free is not None and sum(parts.values()) > free:
        field = max(parts, key=parts.get)
        key = next(k for k, name in LEARNER_KEYS.items() if name == field)
        raise ConfigError(
            f"config key {key}: the learner would need about {_bytes_text(sum(parts.values()))} of memory "
            f"({_bytes_text(parts[field])} of it for {key}={getattr(learner, field)}), this machine has "
            f"{_bytes_text(free)} available"
        )


def _bytes_text(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB", "TB", "PB"):
        if n < 1000 or unit == "PB":
            return f"{n:.3g} {unit}"
        n /= 1000
    return f"{n:.3g} EB"


def _plain(node) -> dict:
    return OmegaConf.to_container(node, resolve=True)


def make_oracle_from_config(oracle: DictConfig):
    """The oracle of the ``oracle`` config group (:func:`snn_cl.pipeline.make_oracle_from_choice`)."""
    from snn_cl.pipeline import make_oracle_from_choice

    return make_oracle_from_choice(_plain(oracle))


def sequence_loaders(cfg: DictConfig) -> dict:
    """``{index: callable}`` building (or loading from the caches) each sequence of ``data.sequences``,
    labelled by the configured oracle (:func:`snn_cl.pipeline.sequence_loaders`)."""
    return _sequence_loaders(_plain(cfg.data), _plain(cfg.oracle), bool(cfg.progress))


def _sequence_loaders(data: dict, oracle: dict, progress: bool) -> dict:
    from snn_cl.pipeline import sequence_loaders as pipeline_loaders

    loaders = pipeline_loaders(data, oracle, progress=progress)
    if data["kind"] != "recording":
        return loaders
    return {i: _named_recording(i, load) for i, load in loaders.items()}


def _named_recording(i: int, load):
    """A recording's loader whose unreadable file ends the app in one line naming its key."""
    from snn_cl.events import EventFileError

    def named():
        try:
            return load()
        except EventFileError as exc:  # SequenceFileError too: a saved sequence folder
            raise ConfigError(f"config key data.sequences[{i}]: {' '.join(str(exc).split())}") from None

    return named


def prepare_sequences(cfg: DictConfig, loaders: dict) -> dict:
    """The sequences of ``loaders`` built and labelled in ``cfg.prepare_workers`` processes at once
    (:func:`snn_cl.pipeline.prepare_sequences`); ``prepare_workers: 1`` keeps the lazy loaders."""
    from snn_cl.pipeline import prepare_sequences as pipeline_prepare

    return pipeline_prepare(
        _plain(cfg.data), _plain(cfg.oracle), loaders, int(cfg.prepare_workers), progress=bool(cfg.progress)
    )


def train_sequences(plan: RunPlan) -> tuple[dict, list] | None:
    """The CNN's offline training sequences from ``train_data``: ``({key: loader}, [key per fold])``,
    fold ``i``'s key naming the learning sequence of ``train_data.data``'s fold ``i`` (keys
    ``train_data:<index into train_data.data.sequences>``); None without ``train_data`` or without a
    CNN (the SNN learns on each fold's own learning sequence)."""
    from snn_cl.pipeline import prepare_sequences as pipeline_prepare

    train = plan.train_data
    if train is None or plan.baseline is None:
        return None
    data, oracle = train["data"], train["oracle"]
    loaders = _sequence_loaders(data, oracle, plan.progress)
    needed = sorted({int(fold[0]) for fold in data["folds"]})
    loaders = pipeline_prepare(
        data, oracle, {i: loaders[i] for i in needed}, plan.prepare_workers, progress=plan.progress
    )
    keys = [f"train_data:{int(fold[0])}" for fold in data["folds"]]
    return {f"train_data:{i}": loaders[i] for i in needed}, keys


def _negatives_path(value) -> Path:
    """The recording ``negatives`` names: a file or folder, else an asset (``davis346_street.aedat4``);
    refused, naming the key, when it is neither or does not start as a recording."""
    from snn_cl.assets import ASSETS, AssetError, asset_path

    path = Path(str(value)).expanduser()
    if not path.exists():
        if str(value) not in ASSETS:
            raise ConfigError(
                f"config key negatives: expected a recording (an event file or a saved sequence folder) or an "
                f"asset name ({', '.join(sorted(a for a in ASSETS if a.endswith(('.aedat4', '.aedat'))))}), "
                f"got {value!r}: no such file or folder"
            )
        try:
            path = asset_path(str(value))
        except AssetError as exc:
            raise ConfigError(f"config key negatives ({value}): {str(exc).splitlines()[0]}") from None
    try:
        _check_recordings([str(path)], "negatives")
    except ConfigError as exc:
        raise ConfigError(str(exc).replace("config key negatives.sequences[0]", "config key negatives")) from None
    return path


def negatives_sequence(
    value, oracle: dict, downsample: int, input_size: tuple[int, int] | None, *, progress: bool = False
):
    """The ``negatives`` recording ``value`` (a path, or the name of an asset such as
    ``davis346_street.aedat4``) read and labelled by the run's ``oracle`` (its plain section); None
    without it.  With the ``ground-truth`` oracle, the
    recording's own exact boxes when it has them (a saved synthetic scene), else the default oracle
    (a real recording has none).  Refused with one line naming the key when its sensor, downsampled
    by ``data.downsample``, is not the network's input size or the oracle finds people in every frame."""
    if value is None:
        return None
    from snn_cl.data.sequence import Sequence, load_sequence
    from snn_cl.events import EventFileError, read_recording
    from snn_cl.labels.labelling import label_sequence

    path = _negatives_path(value)
    try:
        sequence = load_sequence(path) if path.is_dir() else Sequence.from_recording(read_recording(path))
    except (EventFileError, OSError, ValueError) as exc:
        raise ConfigError(f"config key negatives: {' '.join(str(exc).split())}") from None
    from snn_cl.pipeline import make_oracle_from_choice

    if oracle["name"] != "ground-truth" or sequence.boxes is not None:
        labeller = make_oracle_from_choice(oracle)
    else:  # a real recording has no exact boxes: the default oracle labels it
        from snn_cl.labels.registry import default_oracle

        labeller = default_oracle()
    sequence = label_sequence(sequence, labeller, progress=progress)
    size = sequence.sensor_size.height // downsample, sequence.sensor_size.width // downsample
    if input_size is not None and tuple(size) != tuple(input_size):
        raise ConfigError(
            f"config key negatives: {path} gives a {size[0]}x{size[1]} (H x W) input after data.downsample, "
            f"the network takes {input_size[0]}x{input_size[1]}"
        )
    if sequence.oracle_boxes is None or all(len(b) for b in sequence.oracle_boxes):
        raise ConfigError(f"config key negatives: {path}: the oracle finds people in every frame (or it has no frames)")
    return sequence


class StoredFold(NamedTuple):
    """One (seed, fold) of a finished run, rebuilt to be tested again (:func:`stored_folds`)."""

    seed: int
    fold: int
    learned_on: int  # index into data.sequences
    tested_on: int
    detector: object  # the ContinualDetector, its learned state loaded from the fold's checkpoint
    sequence: object  # the Sequence data.sequences[tested_on], labelled by the run's oracle
    inputs: object  # the run's snn_cl.learn.InputSettings: test_sequence(detector, sequence, inputs)


def stored_detector_state(fold_dir: Path) -> dict:
    """The learner's state in a finished fold's ``checkpoint.pt``, read without running code
    (:func:`snn_cl._stored.load_torch_state`); a checkpoint whose header names another learning run
    than the fold's ``learn.json`` is refused before it is unpickled (:class:`snn_cl._stored.StoredFileError`)."""
    from snn_cl._stored import OtherRunError, StoredFileError, load_torch_state, read_json_object, read_torch_header

    checkpoint = Path(fold_dir) / "checkpoint.pt"
    expected = read_json_object(Path(fold_dir) / "learn.json").get("fingerprint")
    made_by = read_torch_header(checkpoint).get("fingerprint")
    if expected is not None and made_by is not None and made_by != expected:
        raise OtherRunError(checkpoint, "was made by another learning run than the fold's learn.json")
    state, _ = load_torch_state(checkpoint)
    detector = state.get("detector")
    if not isinstance(detector, dict) or "module" not in detector:
        raise StoredFileError(checkpoint, "not a learner checkpoint (no detector state)")
    return detector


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
    inputs = input_settings(cfg)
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
            state = stored_detector_state(run / f"seed{seed}" / f"fold{fold}")
            for key in sorted(loaders) if every_sequence else [test_key]:
                detector = ContinualDetector(config, **test_time)
                detector.load_checkpoint_state(state)
                yield StoredFold(seed, fold, int(learn_key), int(key), detector, sequence(key), inputs)


def run(cfg: DictConfig, out_dir: Path) -> dict:
    """Run the configured protocol, writing into ``out_dir``; returns the metrics dict.

    Every value is checked first and the run's :class:`RunPlan` built (:func:`plan_run`), the oracle
    built once (:func:`check_oracle`), then ``out_dir`` is locked for this process (a second run in it
    is refused naming the first: :class:`snn_cl._locks.FolderBusyError`), then the sequences are built
    and the protocol runs, from the plan alone."""
    from snn_cl._locks import LOCK_NAME, FolderLock

    plan = plan_run(cfg)
    check_oracle(cfg)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with FolderLock(out_dir / LOCK_NAME, f"run folder {out_dir}"):
        return _run_locked(plan, out_dir)


def _run_locked(plan: RunPlan, out_dir: Path) -> dict:
    from snn_cl.events import EventFileError
    from snn_cl.learn import ContinualDetector, run_protocol
    from snn_cl.pipeline import prepare_sequences as pipeline_prepare

    if plan.threads:
        from snn_cl.runtime import set_threads

        set_threads(plan.threads)  # torch's threads and numpy's / scikit-learn's pools (threadpoolctl)
    if any(plan.learner[flag] for flag in ("fused", "sparse_kernels", "readout_direct")):
        # the first run on a machine compiles the C++ kernels (~30-40 s): do it while the first
        # sequence is built and labelled instead of at the first learning step
        from snn_cl.nn import backend

        backend.prebuild()
    if plan.baseline is None and plan.train_data is not None:
        log.info(
            "train_data is the CNN baselines' offline training set: the SNN learns on each fold's learning sequence"
        )
    try:
        loaders = _sequence_loaders(plan.data, plan.oracle, plan.progress)
        loaders = pipeline_prepare(plan.data, plan.oracle, loaders, plan.prepare_workers, progress=plan.progress)
    except EventFileError as exc:  # a recording that a worker process could not read
        paths = [str(Path(p).expanduser()) for p in plan.data["sequences"]]
        where = f"[{paths.index(str(exc.path))}]" if exc.path is not None and str(exc.path) in paths else ""
        raise ConfigError(f"config key data.sequences{where}: {' '.join(str(exc).split())}") from None
    size = plan.input_size
    if size is None:  # recordings: the sensor is known once the first one is read
        first = loaders[0]()
        loaders[0] = lambda seq=first: seq
        factor = plan.inputs.downsample
        size = first.sensor_size.height // factor, first.sensor_size.width // factor
        _check_input_size(size, factor)
        check_learner_fits(plan.learner_config(size), size)
    negatives = negatives_sequence(plan.negatives, plan.oracle, plan.inputs.downsample, size, progress=plan.progress)
    train = train_sequences(plan)
    train_keys = None
    if train is not None:
        loaders = {**loaders, **train[0]}
        train_keys = train[1]
    learner = plan.learner_config(size)
    person = plan.person_size
    if person is None:

        def make_detector(seed):
            return ContinualDetector(replace(learner, seed=seed))
    else:

        def make_detector(seed, learn_sequence):
            from snn_cl.labels.scale import network_for_people

            if person == "auto":
                width, height = _person_size(learn_sequence, plan.inputs.label_source, size)
            else:
                width, height = (float(v) for v in person)
            sizes = network_for_people(width, height, size)
            log.info(f"{learn_sequence.name}: people {width:.1f} x {height:.1f} px -> model sizes {sizes}")
            return ContinualDetector(replace(learner, seed=seed, **sizes))

    return run_protocol(
        loaders,
        plan.folds,
        make_detector,
        out_dir,
        seeds=plan.seeds,
        settings=plan.settings,
        inputs=plan.inputs,
        progress=plan.progress,
        tensorboard=plan.tensorboard,
        checkpoint_every=plan.checkpoint_every,
        log_every=plan.log_every,
        image_every=plan.image_every,
        config=plan.config,
        baseline=plan.baseline,
        train_keys=train_keys,
        negatives=negatives,
        offline_from=plan.offline_from,
    )


def _person_size(sequence, source: str, input_size) -> tuple[float, float]:
    """The median person box of ``sequence``'s labels (``eval.label_source``) in network-input pixels."""
    from snn_cl.labels.scale import person_size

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
    from snn_cl.eval.registry import HEADLINE, contender_key
    from snn_cl.eval.registry import metrics as registered_metrics

    n = len(metrics["seeds"])
    key = contender_key(metrics)  # the contender's scores: under "snn" in files written before they had their own
    over = (
        f"mean of {n} seeds [95 % interval]"
        if n > 1
        else f"seed {metrics['seeds'][0]}; one seed gives no interval, seeds=10 for means with intervals"
    )
    from snn_cl.learn.contenders import contender_label

    name = contender_label(metrics.get("detector", "snn"))
    summary = metrics["summary"]
    reference = metrics.get("reference", "density")
    lines = [f"peak F1 ({over}); the reference: {reference_label(reference)}, no learning"]
    for i, row in enumerate(metrics["folds"]):
        strong = f", reference {row['reference_peak_f1']:.3f}" if "reference_peak_f1" in row and n == 1 else ""
        if "minus_reference" in row and n > 1:
            strong = f", {name} - reference (paired) {interval_text(row['minus_reference'])}"
        lines.append(
            f"fold {i}: learn {row['learn_sequence']} -> test {row['test_sequence']}: {name} "
            f"{interval_text(row[key])}, event density {interval_text(row['density'])}{strong}"
        )
    n_folds = len(metrics["folds"])
    curve = f"{n_folds}-fold averaged PR curve" if n_folds > 1 else "the fold's PR curve"
    if "reference" in summary:
        lines.append(
            f"{curve}: {name} {interval_text(summary[key])}, reference {interval_text(summary['reference'])}, "
            f"{name} - reference (paired) {interval_text(summary['minus_reference'])}"
        )
        lines.append(
            f"{curve}: event density {interval_text(summary['density'])}, {name} - event density (paired) "
            f"{interval_text(summary['difference'])}"
        )
    else:  # a run scored before the references were
        lines.append(
            f"{curve}: {name} {interval_text(summary[key])}, event density {interval_text(summary['density'])}, "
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
            f"refined - {name} (paired) {interval_text(refined[f'minus_{key}'])}, refined - reference (paired) "
            f"{interval_text(against)}"
        )
    labels = {m.name: m.label for m in registered_metrics()}
    for metric_name, entry in metrics.get("by_metric", {}).items():  # the metrics beside the peak F1
        if metric_name != HEADLINE:
            lines.append(
                f"{labels.get(metric_name, metric_name)} ({curve}): {name} {interval_text(entry[key])}, reference "
                f"{interval_text(entry['reference'])}, {name} - reference (paired) "
                f"{interval_text(entry['minus_reference'])}, event density {interval_text(entry['density'])}"
            )
    if "negatives" in metrics:
        neg = metrics["negatives"]
        lines.append(
            f"false alarms per frame on {metrics.get('negatives_recording', 'the recording without people')} "
            f"({neg['frames_per_fold'][0]} of its {neg['frames_total_per_fold'][0]} frames without people), each "
            f"detector at its peak threshold on the test folds: {name} {interval_text(neg.get(key, neg.get('snn')))}, reference "
            f"{interval_text(neg['reference'])}, event density {interval_text(neg['density'])}"
        )
    if metrics.get("train_sequences"):
        lines.append(f"{name} trained offline on: {', '.join(metrics['train_sequences'])} (one per fold)")
    lines.append(f"PR plot: {metrics['plots']['pr']}")
    montages = metrics["plots"]["montages"]
    lines.extend(f"montage: {m}" for m in montages[:3])
    if len(montages) > 3:
        lines.append(f"... and {len(montages) - 3} more montages (one per seed and fold)")
    return lines
