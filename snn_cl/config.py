"""The main job's structured config: one dataclass per config group, the schema of ``configs/``.

Hydra's structured-config schema pattern (version_base 1.3): each dataclass is stored in Hydra's
``ConfigStore`` (:func:`store_schemas`, run at import), and each YAML of ``configs/`` names its
group's schema first in its defaults list, so the YAML fills the schema and a key the schema does
not have (``learner.lamda_u=0.1``, ``+learner.lamda_u=0.1``, or a misspelt key in a YAML file) is
refused by OmegaConf while Hydra composes the config, before any work:

================  ==========================================  ==============================
group             dataclass                                    schema in the ConfigStore
================  ==========================================  ==============================
(root)            :class:`RunConfig` (the run settings)        ``config_schema``
``data``          :class:`VtestDroneData`,                     ``data/vtest_drone_schema``,
                  :class:`SyntheticData`,                      ``data/synthetic_schema``,
                  :class:`RecordingData` (a                    ``data/recording_schema``
                  :class:`DataSection` each)
``oracle``        :class:`OracleSection`                       ``oracle/schema``
``model``         :class:`ModelSection` (:class:`LIFSection`,  ``model/schema``
                  :class:`PSCSection`)
``learner``       :class:`LearnerSection`                      ``learner/schema``
``eval``          :class:`EvalSection`                         ``eval/schema``
``baseline``      :class:`BaselineSection`                     ``baseline/schema``
``train_data``    :class:`TrainDataSection` (or null: a        (its options name the data and
                  ``data`` and an ``oracle`` section)          oracle schemas above)
================  ==========================================  ==============================

The library's settings ARE the schema of the ``model``, ``learner``, ``eval`` and ``baseline`` groups:
each field of :class:`~snn_cl.learn.LearnerConfig`, :class:`~snn_cl.eval.EvalSettings` and
:class:`~snn_cl.baselines.BaselineConfig` that a run's config sets declares, beside its default, its
constraint and its config key (``lr: float = constrained(5e-6, Interval(...), config="learner.lr")``,
:func:`snn_cl._validation.constrained`), and the section dataclasses here are read off those fields
(:data:`LIBRARY_SETTINGS`): one schema field per library field, its default the library's, its
metadata naming the field it sets (``learner_field``, ``eval_field``, ``baseline_field``), a
subsection where the key goes one level deeper (``model.lif.tau_mem``).  The app's own values (data,
oracle, the run settings, ``model.person_size``, ``eval.label_source``, ``baseline.cnn``) are declared
here with their constraint (``constraint``) and no default: the YAML gives them.  The YAML files state
only what differs from the schema (``configs/learner/paper.yaml`` states nothing).
:data:`APP_CONSTRAINTS`, the one table the app checks every key against, is read off the schema, and
so is :data:`LEARNER_KEYS`.  Fields are typed ``Any``: the constraints check the values, so OmegaConf
converts nothing (a typed field would turn ``learner.lambda_u=2`` into ``2.0`` and accept ``1`` or
``"yes"`` for ``true``, which the library refuses).

Adding a knob of the library: one field in its settings class, with its default, constraint and
config key (``constrained(default, constraint, config="learner.name")``), used where it acts; the
schema, the checks and ``snn-cl-run learner.name=...`` follow.  A value of the app's own: a field here,
``_value(constraint)``, and its line, with a comment, in the group's YAML.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Iterator
from dataclasses import dataclass, field, fields, is_dataclass
from typing import Any, Optional, Union, get_args, get_origin, get_type_hints

from snn_cl._optional import require
from snn_cl._validation import Check, Constraint, Interval, IntList, NoneOr, Options
from snn_cl.baselines.train import BASELINE_CONSTRAINTS, BaselineConfig
from snn_cl.eval.collect import setting_text
from snn_cl.eval.settings import EVAL_CONSTRAINTS, EvalSettings
from snn_cl.labels.registry import oracle_names
from snn_cl.learn.detector import LEARNER_CONSTRAINTS, LearnerConfig
from snn_cl.learn.protocol import seed_list
from snn_cl.pipeline import DATA_KINDS

_omegaconf = require("omegaconf", "snn_cl.config (the main job's configs)")
MISSING, OmegaConf = _omegaconf.MISSING, _omegaconf.OmegaConf

__all__ = [
    "RunConfig",
    "DataSection",
    "VtestDroneData",
    "SyntheticData",
    "RecordingData",
    "OracleSection",
    "ModelSection",
    "LIFSection",
    "PSCSection",
    "LearnerSection",
    "EvalSection",
    "BaselineSection",
    "TrainDataSection",
    "DATA_SCHEMAS",
    "APP_CONSTRAINTS",
    "LEARNER_KEYS",
    "EVAL_KEYS",
    "learner_values",
    "build_learner_config",
    "build_eval_settings",
    "build_baseline_config",
    "result_configuration",
    "unknown_keys",
    "unknown_key_message",
    "store_schemas",
]


def _value(constraint: Constraint | None = None):
    """One of the app's own values: given by the YAML, checked by ``constraint`` (None: by the
    app's checks of values that depend on each other, or by the code that reads it)."""
    return field(default=MISSING, metadata={"constraint": constraint})


_COUNT, _FLAG = Interval(int, 1, None), Options((True, False))


# ---------------------------------------------------------------------------------------- data
@dataclass
class DataSection:
    """What every data kind has; ``sequences`` and ``folds`` are checked together, per kind."""

    kind: Any = _value(Options(DATA_KINDS))
    sequences: Any = _value()
    folds: Any = _value()
    downsample: Any = _value(_COUNT)
    dt_us: Any = _value(_COUNT)


def _trajectory_seeds(value) -> bool:
    """A non-empty list whose entries are each a trajectory seed (an integer >= 0) or a non-empty
    list of them (the flights joined into one long sequence, ``data=vtest_drone_long``)."""
    items = list(value)  # not a list: TypeError, refused by Check
    seed, seeds = Interval(int, 0, None), IntList(0)
    return (
        not isinstance(value, (str, bytes))
        and bool(items)
        and all(seed.accepts(v) or (not isinstance(v, (str, bytes)) and seeds.accepts(v)) for v in items)
    )


_TRAJECTORY_SEEDS = Check(
    _trajectory_seeds,
    "a non-empty list with one entry per sequence, each a trajectory seed (an integer >= 0) "
    "or a non-empty list of them (flights joined into one sequence)",
)


def _zoom_range(value) -> bool:
    low, high = (float(v) for v in value)
    return 1.0 <= low <= high and not isinstance(value, (str, bytes))


@dataclass
class VtestDroneData(DataSection):
    """``data=vtest_drone``, ``data=vtest_drone_tune``, ``data=vtest_drone_long`` and
    ``data=vtest_drone_long_tune``: the emulated vtest-drone benchmark."""

    trajectory_seeds: Any = _value(NoneOr(_TRAJECTORY_SEEDS))
    # the virtual drone's flight: zoom 1 = the widest view; the close-flight variant flies nearer
    zoom_range: Any = _value(Check(_zoom_range, "a pair [z_min, z_max] with 1 <= z_min <= z_max"))
    pan_speed_px_s: Any = _value(Interval(float, 0.0, None, closed="neither"))
    emulator: Any = _value(Options(("davis346", "textbook")))
    cache_dir: Any = _value()


@dataclass
class SyntheticData(DataSection):
    """``data=synthetic``: procedural scenes with exact boxes."""

    duration_s: Any = _value(Interval(float, 0.0, None, closed="neither"))
    n_people: Any = _value(Interval(int, 0, None))
    cache_dir: Any = _value()


@dataclass
class RecordingData(DataSection):
    """``data=recording``: event recordings with RGB/APS frames."""

    sort: Any = _value(_FLAG)


#: the schema of each data kind, stored as ``data/<kind>_schema``
DATA_SCHEMAS = {"vtest_drone": VtestDroneData, "synthetic": SyntheticData, "recording": RecordingData}


# -------------------------------------------------------------------------------------- oracle
@dataclass
class OracleSection:
    """The on-line labeller (:func:`snn_cl.pipeline.make_oracle_from_choice`)."""

    name: Any = _value(Options(tuple(oracle_names())))
    params: Any = _value()
    tile: Any = _value()


# ------------------------------------------------- model, learner, eval, baseline: the library's
#: the library's settings classes whose fields a run's config sets, each with the metadata name its
#: schema fields carry (``learner_field``: the LearnerConfig field the config key sets)
LIBRARY_SETTINGS = ((LearnerConfig, "learner_field"), (EvalSettings, "eval_field"), (BaselineConfig, "baseline_field"))


def _person_size(value) -> bool:
    if value is None or value == "auto":
        return True
    width, height = (float(v) for v in value)
    return 0 < width < math.inf and 0 < height < math.inf and not isinstance(value, (str, bytes))


@dataclass
class _ModelOwn:
    person_size: Any = _value(Check(_person_size, "null, 'auto' or [width, height] in pixels of the network input"))


@dataclass
class _EvalOwn:
    label_source: Any = _value(Options(("auto", "oracle", "ground_truth")))


@dataclass
class _BaselineOwn:
    cnn: Any = _value(_FLAG)
    # a finished CNN run whose offline trainings this run tests (and fine-tunes) instead of training again
    offline_from: Any = field(
        default=None,
        metadata={"constraint": NoneOr(Check(lambda v: isinstance(v, str) and bool(v.strip()), "a run folder"))},
    )


#: the sections read off the library's fields: ``{config section: (class name, the app's own fields, doc)}``
_SECTIONS = {
    "model": (
        "ModelSection",
        _ModelOwn,
        """The SNN and readout sizes and constants (the ``model`` group).  ``person_size`` (null, ``auto``
    or ``[width, height]`` in network-input pixels): when set, the coding kernel, stride and readout
    kernel come from :func:`snn_cl.labels.scale.network_for_people` instead of the three keys
    (``auto``: the median oracle box of each fold's learning sequence).""",
    ),
    "model.lif": ("LIFSection", None, "The coding layer's LIF neurons (``model.lif``)."),
    "model.psc": ("PSCSection", None, "The post-synaptic currents (``model.psc``)."),
    "learner": ("LearnerSection", None, "The continual rules and their strengths (the ``learner`` group)."),
    "eval": (
        "EvalSection",
        _EvalOwn,
        "Post-processing and scoring (:class:`~snn_cl.eval.EvalSettings`) and what is scored against.",
    ),
    "baseline": (
        "BaselineSection",
        _BaselineOwn,
        """The detector under test: the SNN (``baseline=none``, the default) or one of the paper's
    offline-trained CNN baselines (``baseline=cnn_rgb`` / ``cnn_dvs``, :mod:`snn_cl.baselines`).""",
    ),
}


def _library_keys() -> list[tuple[str, str, dataclasses.Field]]:
    """``(config key, binding, library field)`` of every library field a run's config sets, in the
    library classes' field order (the composed config's key order)."""
    return [
        (f.metadata["config"], binding, f)
        for cls, binding in LIBRARY_SETTINGS
        for f in fields(cls)
        if "config" in f.metadata
    ]


def _section_schema(section: str):
    """The schema dataclass of ``section``: the app's own fields, then one field per library field
    whose config key lies in it (its default the library's, its metadata naming the field), with a
    subsection where a key goes one level deeper (``model.lif.tau_mem``)."""
    name, own, doc = _SECTIONS[section]
    specs, seen = [], set()
    for key, binding, f in _library_keys():
        parent, _, leaf = key.rpartition(".")
        if parent == section:
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            specs.append((leaf, Any, field(default=default, metadata={binding: f.name})))
        elif parent.startswith(section + ".") and parent not in seen:
            seen.add(parent)
            sub = _section_schema(parent)
            specs.append((parent[len(section) + 1 :].split(".")[0], sub, field(default_factory=sub)))
    schema = dataclasses.make_dataclass(name, specs, bases=(own,) if own else ())
    schema.__module__, schema.__qualname__, schema.__doc__ = __name__, name, doc
    _SCHEMAS[section] = schema
    return schema


_SCHEMAS: dict = {}
ModelSection = _section_schema("model")
LIFSection, PSCSection = _SCHEMAS["model.lif"], _SCHEMAS["model.psc"]
LearnerSection = _section_schema("learner")
EvalSection = _section_schema("eval")
BaselineSection = _section_schema("baseline")


# ---------------------------------------------------------------------------------- train_data
@dataclass
class TrainDataSection:
    """The CNN baselines' offline training set when it is not the folds' own learning sequences
    (``train_data=vtest_drone``, ``train_data=synthetic_paper``; ``train_data=none`` leaves it null):
    a data choice and the oracle that labels it.  Fold ``i``'s CNN trains on the learning sequence of
    this data's fold ``i`` (so both have as many folds) and is tested on the run's fold ``i``."""

    data: DataSection = MISSING
    oracle: OracleSection = MISSING


# ------------------------------------------------------------------------------------ the root
@dataclass
class RunConfig:
    """The whole main job: the groups (chosen by ``configs/config.yaml``'s defaults list) and the
    run settings.  Field order is the composed config's key order (and ``metrics.json``'s)."""

    oracle: OracleSection = MISSING
    data: DataSection = MISSING
    model: ModelSection = MISSING
    learner: LearnerSection = MISSING
    eval: EvalSection = MISSING
    baseline: BaselineSection = MISSING
    train_data: Optional[TrainDataSection] = None
    seeds: Any = _value(Check(lambda v: bool(seed_list(v)), "a count >= 1 or a list of distinct integers >= 0"))
    threads: Any = _value(NoneOr(_COUNT))
    prepare_workers: Any = _value(_COUNT)
    max_steps: Any = _value(NoneOr(_COUNT))
    progress: Any = _value(_FLAG)
    log_every: Any = _value(_COUNT)
    image_every: Any = _value(_COUNT)
    checkpoint_every: Any = _value(_COUNT)
    tensorboard: Any = _value(_FLAG)
    negatives: Any = _value(NoneOr(Check(lambda v: isinstance(v, str) and bool(v.strip()), "a path or an asset name")))


def _section_type(kind):
    """The dataclass of a schema field (``Optional[TrainDataSection]`` -> ``TrainDataSection``), else ``kind``."""
    if get_origin(kind) is Union:
        inner = [k for k in get_args(kind) if k is not type(None)]
        if len(inner) == 1 and is_dataclass(inner[0]):
            return inner[0]
    return kind


def _leaves(cls, prefix: str = "") -> Iterator[tuple[str, dataclasses.Field]]:
    """``(config key, field)`` of every leaf of the schema ``cls``; ``data`` walks every kind's."""
    hints = get_type_hints(cls)
    for f in fields(cls):
        kind = _section_type(hints[f.name])
        if is_dataclass(kind):
            for schema in DATA_SCHEMAS.values() if kind is DataSection else (kind,):
                yield from _leaves(schema, f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}", f


def _constraint(f: dataclasses.Field) -> Constraint | None:
    if "learner_field" in f.metadata:
        return LEARNER_CONSTRAINTS[f.metadata["learner_field"]]
    if "eval_field" in f.metadata:
        return EVAL_CONSTRAINTS[f.metadata["eval_field"]]
    if "baseline_field" in f.metadata:
        return BASELINE_CONSTRAINTS[f.metadata["baseline_field"]]
    return f.metadata["constraint"]


#: every config key -> its constraint: the library's own for the fields that set a LearnerConfig
#: or EvalSettings field, the app's for its own values (read off the schema's fields)
APP_CONSTRAINTS = {key: c for key, f in _leaves(RunConfig) if (c := _constraint(f)) is not None}
#: config key -> the LearnerConfig field it sets (``model.lif.tau_mem`` -> ``tau_mem``)
LEARNER_KEYS = {key: f.metadata["learner_field"] for key, f in _leaves(RunConfig) if "learner_field" in f.metadata}
#: config key -> the EvalSettings field it sets
EVAL_KEYS = {key: f.metadata["eval_field"] for key, f in _leaves(RunConfig) if "eval_field" in f.metadata}


def _schema_fields(schema, node) -> dict:
    """``{name: type}`` of the fields of ``schema`` as ``node`` holds it: a data section by its kind."""
    if schema is DataSection:
        schema = DATA_SCHEMAS.get(node.get("kind") if OmegaConf.is_dict(node) else None, DataSection)
    return {name: _section_type(kind) for name, kind in get_type_hints(schema).items()}


def unknown_keys(cfg, schema=RunConfig, prefix: str = "") -> list[tuple[str, list[str]]]:
    """``(config key, the keys its section has)`` of each key of ``cfg`` that the schema lacks.

    Hydra refuses such a key while it composes, except one added with ``+key=value`` (it opens the
    section for it); a stored config read back as a plain mapping has no schema at all."""
    found = []
    hints = _schema_fields(schema, cfg)
    for key in cfg:
        if not prefix and key == "hydra":
            continue
        if key not in hints:
            found.append((f"{prefix}{key}", list(hints)))
        elif is_dataclass(hints[key]) and OmegaConf.is_dict(cfg[key]):
            found += unknown_keys(cfg[key], hints[key], f"{prefix}{key}.")
    return found


def unknown_key_message(key: str, names) -> str:
    """``config key <key>: not a key of the <section> config`` and the nearest key it has."""
    section, _, leaf = key.rpartition(".")
    close = difflib.get_close_matches(leaf, list(names), n=1)
    hint = f"did you mean {section + '.' if section else ''}{close[0]}?" if close else f"its keys: {', '.join(names)}"
    return f"config key {key}: not a key of the {section + ' ' if section else ''}config ({hint})"


def _section_values(node, schema, binding: str) -> dict:
    """``{library field: value}`` of the leaves of ``schema`` bound by ``binding`` read from
    ``node`` (a composed section, a plain mapping such as a stored ``metrics.json`` config, or a
    dataclass); a key the node lacks takes the library's default."""
    node = OmegaConf.create(node) if not OmegaConf.is_config(node) else node
    return {
        f.metadata[binding]: OmegaConf.select(node, key, default=f.default)
        for key, f in _leaves(schema)
        if binding in f.metadata
    }


def learner_values(model, learner) -> dict:
    """``{LearnerConfig field: value}`` of the fields the ``model`` and ``learner`` sections set
    (every field but the input size, the step and the seed)."""
    return {
        **_section_values(model, ModelSection, "learner_field"),
        **_section_values(learner, LearnerSection, "learner_field"),
    }


def build_learner_config(model, learner, *, height: int, width: int, dt: float, seed: int = 0) -> LearnerConfig:
    """The library's flat :class:`~snn_cl.learn.LearnerConfig` from the nested ``model`` and
    ``learner`` sections (each leaf sets the field its schema names), the input size, the step
    and the seed.  ``LearnerConfig`` checks every value (``ValueError`` naming the field)."""
    return LearnerConfig(
        **learner_values(model, learner),
        seed=int(seed),
        dt=float(dt),
        height=int(height),
        width=int(width),
    )


def build_eval_settings(eval_section) -> EvalSettings:
    """The :class:`~snn_cl.eval.EvalSettings` of the ``eval`` section."""
    return EvalSettings(**_section_values(eval_section, EvalSection, "eval_field"))


def build_baseline_config(baseline_section) -> BaselineConfig | None:
    """The :class:`~snn_cl.baselines.BaselineConfig` of the ``baseline`` section, or None for the
    SNN (``cnn: false``, or a stored config from before the group existed)."""
    if baseline_section is None or not bool(OmegaConf.select(OmegaConf.create(baseline_section), "cnn", default=False)):
        return None
    return BaselineConfig(**_section_values(baseline_section, BaselineSection, "baseline_field"))


def store_schemas() -> None:
    """Store every schema in Hydra's ConfigStore (the names in the module docstring's table)."""
    from hydra.core.config_store import ConfigStore

    cs = ConfigStore.instance()
    cs.store(name="config_schema", node=RunConfig, provider="snn_cl")
    for kind, schema in DATA_SCHEMAS.items():
        cs.store(group="data", name=f"{kind}_schema", node=schema, provider="snn_cl")
    for group, schema in (
        ("oracle", OracleSection),
        ("model", ModelSection),
        ("learner", LearnerSection),
        ("eval", EvalSection),
        ("baseline", BaselineSection),
    ):
        cs.store(group=group, name="schema", node=schema, provider="snn_cl")


store_schemas()


# ------------------------------------------------------------------------------ stored results
#: the sections of a stored config that decide a run's results (the rest are how it ran: threads,
#: progress bars, logging, checkpoint cadence), and the keys inside them that are only locations
RESULT_SECTIONS = ("oracle", "data", "model", "learner", "eval", "baseline", "train_data", "max_steps")
# (``baseline.offline_from`` names where a fingerprint-checked offline training was read, not what it is)
LOCATION_KEYS = frozenset({"data.cache_dir", "train_data.data.cache_dir", "baseline.offline_from"})
#: the sections that count only for a CNN run (an SNN run's carry settings it does not use)
CNN_SECTIONS = ("baseline", "train_data")


def _flat(node, prefix: str = "") -> dict:
    if isinstance(node, dict) and node:
        out = {}
        for key, value in node.items():
            out.update(_flat(value, f"{prefix}{key}."))
        return out
    return {prefix[:-1]: node}


def result_configuration(metrics: dict, run_dir=None) -> dict[str, str]:
    """What made a stored run's results, as ``{dotted key: value}`` from its ``metrics.json``: the
    config's result sections (:data:`RESULT_SECTIONS`, locations left out) and ``detector``.

    A library value that a run's config lacks (it was written before the value existed) takes the
    library's default, so older runs pool with newer ones of the same settings; the ``baseline`` and
    ``train_data`` sections count only for a CNN run (an SNN run's carry the unused CNN settings: the
    SNN learns on each fold's learning sequence).  For
    :func:`snn_cl.eval.collect.read_sweep` (``snn-cl collect``).
    """
    config = metrics.get("config") or {}
    detector = str(metrics.get("detector", "snn"))
    sections = [s for s in RESULT_SECTIONS if s not in CNN_SECTIONS or detector != "snn"]
    flat = {}
    for section in sections:
        value = config.get(section)
        if isinstance(value, dict):
            flat.update(_flat(value, f"{section}."))
        elif section == "max_steps":
            flat[section] = value
    for key, f in _leaves(RunConfig):
        bound = any(b in f.metadata for b in ("learner_field", "eval_field", "baseline_field"))
        if bound and key.split(".")[0] in sections and key not in flat and f.default is not MISSING:
            flat[key] = f.default
    items = {key: setting_text(value) for key, value in sorted(flat.items()) if key not in LOCATION_KEYS}
    items["detector"] = detector
    return items
