"""The structured config (snn_cl.config): the schema changes nothing the default run and every data
and oracle option build, its YAML keys are its fields, and a key it does not have is refused
before any work in one line."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from dataclasses import fields, is_dataclass
from typing import get_type_hints

import pytest
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from snn_cl.app import CONFIG_DIR, ConfigError, _input_size, check_config, learner_config
from snn_cl.baselines import BaselineConfig
from snn_cl.config import (
    DATA_SCHEMAS,
    BaselineSection,
    EvalSection,
    LearnerSection,
    ModelSection,
    OracleSection,
    RunConfig,
    build_baseline_config,
    build_eval_settings,
    build_learner_config,
)
from snn_cl.eval import EVAL_CONSTRAINTS, EvalSettings
from snn_cl.learn import LearnerConfig

# captured from the code before the structured config (flat LEARNER_KEYS, plain YAML), 2026-12-17;
# the baseline group (added after: the SNN is the detector under test) is the one new section
BEFORE_DEFAULT_RUN = {
    "oracle": {"name": "yolov3-tiny", "params": {}, "tile": None},
    "data": {
        "kind": "vtest_drone",
        "sequences": [0, 1, 2],
        "folds": [[0, 1], [1, 2], [2, 0]],
        "trajectory_seeds": None,
        # the flight's keys, added later at the build parameters' defaults (the cached sequences' keys)
        "zoom_range": [1.1, 1.8],
        "pan_speed_px_s": 17.0,
        "emulator": "davis346",
        "cache_dir": None,
        "downsample": 2,
        "dt_us": 5000,
    },
    "model": {
        "person_size": None,
        "kernel_size": 30,
        "stride": 5,
        "n_kernels": 64,
        "eta1": 0.07,
        "init_std": 0.01,
        "lif": {"tau_mem": 0.07, "v_th": 0.15},
        "psc": {"tau_syn": 0.01},
        "readout_kernel": 12,
        "readout_input": "rates",
        "window_steps": 20,
        "fused": True,
        "sparse_kernels": True,  # the default since 2026-12-24 (docs/lab/decisions.md, "Spike-driven kernels")
        "readout_direct": False,
        "neuron": "lif",  # added 2026-12-24: the layers' neuron model, by its registered name
    },
    "learner": {
        "lambda_u": 0.2,
        "lambda_s": 0.8,
        "unsupervised": "negative",
        "stdp_mode": "trace",
        "gamma": 0.5,
        "theta_th": 0.2,
        "prune": "step",
        "lr": 5e-06,
        "td_loss": "sum",
        "v_gain": 1.0,
        "readout_every": "step",
        "scaler_momentum": None,
        "scaler_adapts_in_eval": False,
        "label_geometry": "receptive",
        "label_rule": "every_box",
        "eta2": 0.05,
        "weight_decay": 0.002,
        "decay_mode": "step",
        "a_plus": 1.0,
        "a_minus": 0.8,
        "tau_plus": 0.02,
        "tau_minus": 0.008,
        "freeze_phi": False,
    },
    "eval": {
        "eps": 5.0,
        "min_samples": 2,
        "n_thresholds": 101,
        "match_method": "centroid",
        "assignment": "greedy",
        "refine": "none",
        # scoring keys added later: they change no learner fingerprint, only what is scored beside it
        "detector": "dbscan",
        "peak_radius": 4.0,
        "references": ["density", "box:10", "gaussian:3", "box:5x18"],
        "reference": "box:5x18",
        "label_source": "auto",
    },
    "baseline": {
        "cnn": False,
        "offline_from": None,  # added 2026-12-24: a finished CNN run's offline trainings, reused
        "modality": "rgb",
        "epochs": 30,
        "batch_size": 16,
        "lr": 2e-3,
        "weight_decay": 1e-4,
        "flip": True,
        "top_k": 20,
        "min_score": 0.01,
        # added 2026-12-24: on-line fine-tuning (off by default) and the CNN's training set from elsewhere
        "finetune": False,
        "finetune_lr": 2e-4,
        "finetune_steps_per_s": 20.0,
        "finetune_window": 8,
    },
    "train_data": None,
    "seeds": [0],
    "threads": None,
    "prepare_workers": 3,
    "max_steps": None,
    "progress": True,
    "log_every": 50,
    "image_every": 1000,
    "checkpoint_every": 1000,
    "tensorboard": True,
    "negatives": None,  # added 2026-12-24: false alarms on a recording without people
}
BEFORE_DATA = {
    "vtest_drone": BEFORE_DEFAULT_RUN["data"],
    "vtest_drone_tune": {**BEFORE_DEFAULT_RUN["data"], "trajectory_seeds": [100, 101, 102]},
    "synthetic": {
        "kind": "synthetic",
        "sequences": [0, 1],
        "folds": [[0, 1]],
        "duration_s": 20.0,
        "n_people": 2,
        "downsample": 2,
        "dt_us": 5000,
        "cache_dir": None,  # added 2026-12-18: rendered scenes are cached like vtest-drone's
    },
    "recording": {
        "kind": "recording",
        "sequences": ["a.aedat4", "b.aedat4"],
        "folds": [[0, 1]],
        "downsample": 2,
        "dt_us": 5000,
        "sort": False,
    },
}
BEFORE_ORACLE = {
    name: {"name": label, "params": {}, "tile": None}
    for name, label in (
        ("yolov3_tiny", "yolov3-tiny"),
        ("ssdlite", "ssdlite"),
        ("hog", "hog"),
        ("ground_truth", "ground-truth"),
    )
}


def _compose(*overrides):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


def test_the_paper_preset_composes_to_the_same_config_learner_and_scorer_as_before():
    cfg = _compose("preset=paper")
    assert OmegaConf.to_container(cfg, resolve=True) == BEFORE_DEFAULT_RUN  # metrics.json's "config"
    assert isinstance(OmegaConf.to_object(cfg), RunConfig)
    # the learner's dict is what fingerprints hash: unchanged, so cached runs stay valid
    assert learner_config(cfg, _input_size(cfg.data), 0).to_dict() == LearnerConfig().to_dict()
    assert build_eval_settings(cfg.eval) == EvalSettings()
    assert build_baseline_config(cfg.baseline) is None  # the SNN is the detector under test


def test_the_default_preset_is_the_paper_with_a_network_sized_to_the_people():
    default, paper = _compose(), _compose("preset=paper")
    sizes = ("kernel_size", "stride", "readout_kernel")
    assert [default.model[k] for k in sizes] == [10, 3, 5] and [paper.model[k] for k in sizes] == [30, 5, 12]
    # only the sizes differ: every mechanism and constant of the paper is kept
    assert {k: v for k, v in default.model.items() if k not in sizes} == {
        k: v for k, v in paper.model.items() if k not in sizes
    }
    assert default.learner == paper.learner and default.data == paper.data
    learner = learner_config(default, _input_size(default.data), 0)
    assert learner == LearnerConfig(kernel_size=10, stride=3, readout_kernel=5)


@pytest.mark.parametrize("choice, modality", [("cnn_rgb", "rgb"), ("cnn_dvs", "dvs")])
def test_the_baseline_group_builds_the_cnn_config_and_refuses_bad_values(choice, modality):
    cfg = _compose(f"baseline={choice}")
    assert build_baseline_config(cfg.baseline) == BaselineConfig(modality=modality)
    check_config(cfg)
    with pytest.raises(ConfigError, match="baseline.epochs"):
        check_config(_compose(f"baseline={choice}", "baseline.epochs=0"))


@pytest.mark.parametrize("oracle", [None, *BEFORE_ORACLE])
@pytest.mark.parametrize("data", list(BEFORE_DATA))
def test_every_data_and_oracle_option_builds_what_it_built_before(data, oracle, tmp_path, monkeypatch, request):
    overrides = ["preset=paper", f"data={data}", *([f"oracle={oracle}"] if oracle else [])]
    if data == "recording":
        # the recordings must exist to pass the check: two copies of the real one, by relative path
        recording = request.getfixturevalue("davis346_path")
        monkeypatch.chdir(tmp_path)
        for name in ("a.aedat4", "b.aedat4"):
            (tmp_path / name).symlink_to(recording)
        overrides.append("data.sequences=[a.aedat4,b.aedat4]")
    cfg = _compose(*overrides)
    check_config(cfg)
    plain = OmegaConf.to_container(cfg, resolve=True)
    assert plain["data"] == BEFORE_DATA[data]
    default_oracle = "ground_truth" if data == "synthetic" else "yolov3_tiny"  # synthetic learns from its exact boxes
    assert plain["oracle"] == BEFORE_ORACLE[oracle or default_oracle]
    assert {k: v for k, v in plain.items() if k not in ("data", "oracle")} == {
        k: v for k, v in BEFORE_DEFAULT_RUN.items() if k not in ("data", "oracle")
    }
    assert learner_config(cfg, (130, 173), 3) == LearnerConfig(seed=3)
    assert build_eval_settings(cfg.eval) == EvalSettings(**{k: cfg.eval[k] for k in EVAL_CONSTRAINTS})


def test_the_sections_defaults_are_the_librarys():
    built = build_learner_config(ModelSection(), LearnerSection(), height=130, width=173, dt=0.005)
    assert built == LearnerConfig()
    assert build_eval_settings(EvalSection()) == EvalSettings()


def test_a_stored_plain_config_builds_the_same_learner_and_a_key_it_lacks_takes_the_default():
    stored = OmegaConf.create(BEFORE_DEFAULT_RUN)  # experiments/retest.py reads metrics.json's config so
    assert learner_config(stored, (130, 173), 1) == LearnerConfig(seed=1)
    del stored.learner["freeze_phi"]
    stored.learner.lambda_u = 0.1
    assert learner_config(stored, (130, 173)) == LearnerConfig(lambda_u=0.1)


def _yaml_leaves(node, prefix=""):
    """``{dotted key: value}`` of a YAML option file (its defaults list left out)."""
    out = {}
    for key in node:
        if key == "defaults":
            continue
        if OmegaConf.is_missing(node, key):  # ``???``: the user gives it
            out[f"{prefix}{key}"] = "???"
        elif OmegaConf.is_dict(node[key]) and key != "params":
            out.update(_yaml_leaves(node[key], f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = node[key]
    return out


def _schema_fields(schema, prefix=""):
    """``{dotted key: dataclass field}`` of every leaf of ``schema``."""
    hints = get_type_hints(schema)
    out = {}
    for f in fields(schema):
        kind = hints[f.name]
        out.update(_schema_fields(kind, f"{prefix}{f.name}.") if is_dataclass(kind) else {f"{prefix}{f.name}": f})
    return out


def _option_schema(path):
    """The schema an option file of a group fills: the one its defaults list names, or its parent option's."""
    group = path.parent.name
    first = OmegaConf.load(path).defaults[0]
    if isinstance(first, str) and first.endswith("schema"):
        schemas = {"model": ModelSection, "learner": LearnerSection, "eval": EvalSection, "oracle": OracleSection}
        schemas["baseline"] = BaselineSection
        return DATA_SCHEMAS[first.removesuffix("_schema")] if group == "data" else schemas[group]
    return _option_schema(path.parent / f"{first}.yaml")


_OPTION_FILES = sorted(
    p.relative_to(CONFIG_DIR).as_posix()
    for group in ("model", "learner", "eval", "baseline", "oracle", "data")
    for p in (CONFIG_DIR / group).glob("*.yaml")
)


@pytest.mark.parametrize("path", _OPTION_FILES)
def test_each_yaml_states_only_keys_of_its_schema_and_only_what_differs_from_its_defaults(path):
    """The schema holds every default (the library's own for model, learner, eval and baseline): an
    option file states its schema's keys only, and none at the value the schema already gives."""
    from dataclasses import MISSING

    yaml = _yaml_leaves(OmegaConf.load(CONFIG_DIR / path))
    schema = _schema_fields(_option_schema(CONFIG_DIR / path))
    assert set(yaml) <= set(schema), sorted(set(yaml) - set(schema))
    restated = {}
    for key, value in yaml.items():
        default = schema[key].default
        value = OmegaConf.to_container(value) if OmegaConf.is_config(value) else value
        if (
            default not in (MISSING, "???")  # no default (dataclasses'), or one the YAML gives (OmegaConf's)
            and value == (list(default) if isinstance(default, tuple) else default)
        ):
            restated[key] = value
    assert not restated, f"{path} restates the schema's defaults: {restated}"


def test_every_library_knob_is_defined_once_where_it_acts_and_the_schema_reads_it_off():
    """A knob of LearnerConfig, EvalSettings or BaselineConfig is one field there (default, constraint,
    config key); the schema's leaf is read off it, not written again in snn_cl.config."""
    import re
    from pathlib import Path

    import snn_cl.config as config_module
    from snn_cl.config import LIBRARY_SETTINGS

    leaves = _schema_fields(RunConfig)
    for key, leaf in {**_schema_fields(DATA_SCHEMAS["synthetic"], "data."), **leaves}.items():
        leaves.setdefault(key, leaf)
    source = Path(config_module.__file__).read_text()
    bound = 0
    for cls, binding in LIBRARY_SETTINGS:
        for f in fields(cls):
            if "config" not in f.metadata:
                continue
            key = f.metadata["config"]
            assert key in leaves, key  # every knob has its config key
            leaf = leaves[key]
            assert leaf.metadata == {binding: f.name}
            assert leaf.default == (f.default if f.default is not dataclasses.MISSING else f.default_factory())
            name = key.rpartition(".")[2]
            assert not re.search(rf"^\s+{name}: Any = ", source, re.M), f"{key} is written out in snn_cl/config.py"
            bound += 1
    # and each schema leaf bound to the library is one library field's
    assert bound == sum(1 for leaf in leaves.values() if any(b in leaf.metadata for _, b in LIBRARY_SETTINGS))
    assert bound >= 46


@pytest.mark.parametrize(
    "override, message",
    [
        ("learner.lr=2", r"^config key learner\.lr: expected a finite number > 0\.0 and <= 1\.0, got 2$"),
        ("model.lif.tau_mem=0", r"^config key model\.lif\.tau_mem: expected a finite number > 0\.0, got 0$"),
        ("learner.unsupervised=negativ", r"^config key learner\.unsupervised: expected one of 'negative', "),
        ("eval.n_thresholds=1", r"^config key eval\.n_thresholds: expected an integer in \[2, 10001\], got 1$"),
        ("learner.freeze_phi=1", r"^config key learner\.freeze_phi: expected one of True, False, got 1$"),
    ],
)
def test_a_bad_value_of_any_group_is_refused_in_one_line_naming_its_key_and_what_was_expected(override, message):
    with pytest.raises(ConfigError, match=message):
        check_config(_compose(override))


# the LearnerConfig, EvalSettings and BaselineConfig that the default run and baseline=cnn_dvs built
# before the library's fields became the schema (captured from the code of 2026-12-24 before the change)
BEFORE_DEFAULT_LEARNER = {
    "lambda_u": 0.2, "lambda_s": 0.8, "unsupervised": "negative", "stdp_mode": "trace", "gamma": 0.5,
    "theta_th": 0.2, "prune": "step", "lr": 5e-06, "readout_kernel": 5, "window_steps": 20, "td_loss": "sum",
    "v_gain": 1.0, "readout_every": "step", "scaler_momentum": None, "scaler_adapts_in_eval": False,
    "norm_eps": 1e-12, "label_geometry": "receptive", "label_rule": "every_box", "readout_input": "rates",
    "weight_decay": 0.002, "decay_mode": "step", "freeze_phi": False, "fused": True, "sparse_kernels": True,
    "readout_direct": False, "seed": 1, "height": 130, "width": 173, "in_channels": 2, "kernel_size": 10,
    "stride": 3, "n_kernels": 64, "eta1": 0.07, "eta2": 0.05, "v_th": 0.15, "tau_mem": 0.07, "tau_syn": 0.01,
    "a_plus": 1.0, "a_minus": 0.8, "tau_plus": 0.02, "tau_minus": 0.008, "init_std": 0.01, "dt": 0.005,
    "neuron": "lif",  # added 2026-12-24 with the neuron models, at its default
    # sparse_kernels: True since 2026-12-24 (the spike-driven kernels made the default)
}  # fmt: skip
BEFORE_DVS_BASELINE = {
    "modality": "dvs", "epochs": 30, "batch_size": 16, "lr": 0.002, "weight_decay": 0.0001, "flip": True,
    "top_k": 20, "min_score": 0.01, "seed": 0,
    # added 2026-12-24 at their defaults: on-line fine-tuning's library fields (left out of a CNN's
    # fold fingerprint when it is not fine-tuned: tests/test_finetune.py)
    "finetune": False, "finetune_lr": 2e-4, "finetune_steps_per_s": 20.0, "finetune_window": 8,
}  # fmt: skip


def test_the_composed_default_config_builds_the_learner_scorer_and_cnn_it_built_before():
    cfg = _compose()
    assert learner_config(cfg, _input_size(cfg.data), 1).to_dict() == BEFORE_DEFAULT_LEARNER
    assert build_eval_settings(cfg.eval) == EvalSettings(
        eps=5.0, min_samples=2, n_thresholds=101, match_method="centroid", assignment="greedy", refine="none",
        detector="dbscan", peak_radius=4.0, references=["density", "box:10", "gaussian:3", "box:5x18"],
        reference="box:5x18",
    )  # fmt: skip
    assert build_baseline_config(_compose("baseline=cnn_dvs").baseline).to_dict() == BEFORE_DVS_BASELINE


def test_a_misspelt_key_is_refused_before_any_work():
    with pytest.raises(ConfigCompositionException):
        _compose("learner.lamda_u=0.1")  # Hydra refuses it against the schema
    with pytest.raises(ConfigCompositionException):
        _compose("data.duration_s=1")  # a key of another data kind
    # Hydra's +key opens the section for it: the app refuses it, naming the nearest key
    with pytest.raises(
        ConfigError,
        match=r"^config key learner\.lamda_u: not a key of the learner config "
        r"\(did you mean learner\.lambda_u\?\)$",
    ):
        check_config(_compose("+learner.lamda_u=0.1"))
    with pytest.raises(ConfigError, match=r"^config key data\.sequences: expected a value"):
        check_config(_compose("data=recording"))


def test_a_rectangular_readout_kernel_is_a_height_width_pair_checked_before_any_work():
    cfg = _compose("model.readout_kernel=[5,1]")
    check_config(cfg)
    assert learner_config(cfg, (130, 173)).readout_kernel == (5, 1)
    for bad in ("[5,0]", "[5,1,1]", "0"):
        with pytest.raises(ConfigError, match=r"^config key model\.readout_kernel: expected a positive integer r or"):
            check_config(_compose(f"model.readout_kernel={bad}"))


def test_an_own_learner_option_sets_only_what_it_changes(tmp_path):
    (tmp_path / "learner").mkdir()
    (tmp_path / "learner" / "mine.yaml").write_text("defaults:\n  - schema\n  - _self_\nlambda_u: 0.1\n")
    (tmp_path / "learner" / "typo.yaml").write_text("defaults:\n  - schema\n  - _self_\nlamda_u: 0.1\n")
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(
            config_name="config", overrides=["preset=paper", "learner=mine", f"hydra.searchpath=[file://{tmp_path}]"]
        )
        assert learner_config(cfg, (130, 173)) == LearnerConfig(lambda_u=0.1)
        with pytest.raises(ConfigCompositionException):
            compose(config_name="config", overrides=["learner=typo", f"hydra.searchpath=[file://{tmp_path}]"])


@pytest.mark.parametrize("override", ["learner.lamda_u=0.1", "+learner.lamda_u=0.1"])
def test_the_command_line_refuses_a_misspelt_key_in_one_line_with_exit_status_2(tmp_path, override):
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    proc = subprocess.run(
        [sys.executable, "-m", "snn_cl", override, f"hydra.run.dir={tmp_path / 'run'}"],
        cwd=tmp_path,
        env={**env, "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "snn-cl-run: config key learner.lamda_u: not a key of the learner config (did you mean learner.lambda_u?)"
    ]
    assert "Traceback" not in proc.stdout + proc.stderr


def test_the_run_plan_is_built_once_from_the_checked_config_and_holds_everything_the_run_reads(tmp_path):
    from snn_cl.app import RunPlan
    from snn_cl.learn import InputSettings

    cfg = _compose("preset=paper", "max_steps=40", "seeds=2", "eval.label_source=oracle")
    plan = check_config(cfg)  # the checks return the plan: one walk through the config
    assert isinstance(plan, RunPlan)
    assert plan.config == OmegaConf.to_container(cfg, resolve=True)  # metrics.json's "config"
    assert plan.inputs == InputSettings(downsample=2, dt_us=5000, label_source="oracle", max_steps=40)
    assert plan.input_size == (130, 173) and plan.folds == [(0, 1), (1, 2), (2, 0)] and plan.seeds == [0, 1]
    assert plan.learner_config(seed=1) == LearnerConfig(seed=1) == learner_config(cfg, (130, 173), 1)
    assert plan.settings == EvalSettings() and plan.baseline is None and plan.person_size is None
    assert plan.learner_config((40, 60)).grid == LearnerConfig(height=40, width=60).grid  # a recording's size
    with pytest.raises(ConfigError, match=r"^config key model\.kernel_size: expected at most the input's smaller"):
        plan.learner_config((20, 60))
    people = check_config(_compose("model.person_size=[9,25]", "baseline=cnn_dvs"))
    assert people.person_size == [9, 25] and people.baseline == BaselineConfig(modality="dvs")
