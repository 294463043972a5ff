"""The main job's application: the Hydra config checked and turned into objects, then run.

The command is ``snn-cl-run`` (also ``python -m snn_cl``), :mod:`snn_cl.cli.run`; this module is what
it runs, usable without Hydra's command line.  It turns the config groups into objects and runs the paper's protocol
(:func:`snn_cl.learn.protocol.run_protocol`): for each learner seed (``seeds``) and each fold, a fresh
continual learner learns once over one sequence with on-line oracle labels and is tested on another;
the SNN's attention maps and the event-density reference are scored by threshold + DBSCAN, and the
figures are reported as means over seeds with 95 % intervals. Groups: ``data`` (vtest_drone,
vtest_drone_tune, synthetic, recording), ``model`` (the SNN and readout sizes), ``learner`` (the
continual rules and their strengths), ``oracle`` (the labeller), ``eval`` (post-processing and
matching). Every value is checked before any work against one constraint table (the library's own
for the learner and the scorer); a bad one ends the app with one line naming its key (exit status 2).
"""
from __future__ import annotations

from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from snn_cl._validation import Check, Interval, IntList, NoneOr, Options, check_value
from snn_cl.eval.settings import EVAL_CONSTRAINTS
from snn_cl.eval.stats import interval_text
from snn_cl.events.types import SensorSize
from snn_cl.learn.protocol import seed_list

CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"

# config key -> LearnerConfig field; the constraint of each is the library's own (LEARNER_CONSTRAINTS)
LEARNER_KEYS = {
    "model.kernel_size": "kernel_size", "model.stride": "stride", "model.n_kernels": "n_kernels",
    "model.eta1": "eta1", "model.init_std": "init_std", "model.lif.tau_mem": "tau_mem", "model.lif.v_th": "v_th",
    "model.psc.tau_syn": "tau_syn", "model.readout_kernel": "readout_kernel", "model.window_steps": "window_steps",
    "model.fused": "fused", "model.sparse_kernels": "sparse_kernels",
    **{f"learner.{name}": name for name in (
        "lambda_u", "lambda_s", "unsupervised", "stdp_mode", "gamma", "theta_th", "lr", "td_loss", "v_gain",
        "readout_every", "scaler_momentum", "scaler_adapts_in_eval", "label_geometry", "label_rule", "eta2",
        "weight_decay", "decay_mode", "a_plus", "a_minus", "tau_plus", "tau_minus", "freeze_phi")},
}
_COUNT, _FLAG = Interval(int, 1, None), Options((True, False))
#: the app's own values (the data and run settings), checked the same way
APP_CONSTRAINTS = {
    "seeds": Check(lambda v: bool(seed_list(v)), "a count >= 1 or a list of distinct integers >= 0"),
    "threads": NoneOr(_COUNT), "prepare_workers": _COUNT, "max_steps": NoneOr(_COUNT), "progress": _FLAG,
    "log_every": _COUNT, "image_every": _COUNT, "checkpoint_every": _COUNT, "tensorboard": _FLAG,
    "data.kind": Options(("vtest_drone", "synthetic", "recording")),
    "data.downsample": _COUNT, "data.dt_us": _COUNT,
    "data.emulator": Options(("davis346", "textbook")),
    "data.trajectory_seeds": NoneOr(IntList(0)),
    "data.duration_s": Interval(float, 0.0, None, closed="neither"), "data.n_people": Interval(int, 0, None),
    "data.sort": _FLAG,
    "eval.label_source": Options(("auto", "oracle", "ground_truth")),
    **{f"eval.{name}": c for name, c in EVAL_CONSTRAINTS.items()},
}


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


def learner_config(cfg: DictConfig, input_size: tuple[int, int], seed: int = 0):
    """The :class:`~snn_cl.learn.LearnerConfig` of a run for ``seed``; a bad value raises
    :class:`ConfigError` naming its key."""
    from snn_cl.learn import LearnerConfig

    values = {name: OmegaConf.select(cfg, key) for key, name in LEARNER_KEYS.items()}
    height, width = int(input_size[0]), int(input_size[1])
    if values["kernel_size"] > min(height, width):
        raise ConfigError(f"config key model.kernel_size: expected at most the input's smaller side "
                          f"({height}x{width} after data.downsample), got {values['kernel_size']}")
    try:
        return LearnerConfig(**values, seed=int(seed), dt=int(cfg.data.dt_us) / 1e6, height=height, width=width)
    except ValueError as exc:  # every single value was checked by its key: this is a bug, not a typo
        raise ConfigError(f"config: {exc}") from None


def _check_key(cfg: DictConfig, key: str, constraint) -> None:
    if OmegaConf.select(cfg, key, default="__missing__") == "__missing__":
        return  # a key this data kind does not have
    try:
        check_value(f"config key {key}", OmegaConf.select(cfg, key), constraint)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def check_config(cfg: DictConfig) -> None:
    """Refuse, before any work, values that cannot work (naming the key): each value against its
    constraint (the library's own for the learner and the scorer), then the values that depend on
    each other."""
    from snn_cl.labels.registry import oracle_names
    from snn_cl.learn.detector import LEARNER_CONSTRAINTS

    for key, name in LEARNER_KEYS.items():
        _check_key(cfg, key, LEARNER_CONSTRAINTS[name])
    for key, constraint in APP_CONSTRAINTS.items():
        _check_key(cfg, key, constraint)
    _check_key(cfg, "oracle.name", Options(tuple(oracle_names())))
    data = cfg.data
    sequences = list(data.sequences)
    if not sequences:
        raise ConfigError("config key data.sequences: expected at least one sequence")
    for i, fold in enumerate(data.folds):
        if len(fold) != 2 or any(isinstance(k, bool) or not isinstance(k, int) or not 0 <= k < len(sequences)
                                 for k in fold):
            raise ConfigError(f"config key data.folds[{i}]: expected [learn, test] indices into data.sequences "
                              f"(0..{len(sequences) - 1}), got {list(fold)!r}")
    if data.kind == "vtest_drone":
        if any(s not in (0, 1, 2) for s in sequences):
            raise ConfigError(f"config key data.sequences: vtest-drone has sequences 0, 1, 2, got {sequences!r}")
        trajectories = data.get("trajectory_seeds")
        if trajectories is not None and len(trajectories) != len(sequences):
            raise ConfigError(f"config key data.trajectory_seeds: expected one seed per entry of data.sequences "
                              f"({len(sequences)}), got {list(trajectories)!r}")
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

    return pipeline_prepare(_plain(cfg.data), _plain(cfg.oracle), loaders, int(cfg.prepare_workers),
                            progress=bool(cfg.progress))


def run(cfg: DictConfig, out_dir: Path) -> dict:
    """Run the configured protocol, writing into ``out_dir``; returns the metrics dict."""
    from dataclasses import replace

    from snn_cl.eval import EvalSettings
    from snn_cl.learn import ContinualDetector, run_protocol

    check_config(cfg)
    if cfg.get("threads"):
        torch.set_num_threads(int(cfg.threads))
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
        f = int(cfg.data.downsample)
        size = (first.sensor_size.height // f, first.sensor_size.width // f)
    learner = learner_config(cfg, size)
    ev = cfg.eval
    settings = EvalSettings(**{name: ev[name] for name in EVAL_CONSTRAINTS})
    return run_protocol(
        loaders, [tuple(f) for f in cfg.data.folds], lambda seed: ContinualDetector(replace(learner, seed=seed)),
        out_dir, seeds=seed_list(cfg.seeds), settings=settings, downsample=int(cfg.data.downsample),
        dt_us=int(cfg.data.dt_us), label_source=str(ev.label_source), progress=bool(cfg.progress),
        tensorboard=bool(cfg.tensorboard), checkpoint_every=int(cfg.checkpoint_every), max_steps=cfg.max_steps,
        log_every=int(cfg.log_every), image_every=int(cfg.image_every),
        config=OmegaConf.to_container(cfg, resolve=True),
    )


def summary_lines(metrics: dict) -> list[str]:
    """What the main job prints: peak F1 per fold and of the 3-fold averaged curve, SNN and
    reference, as means over seeds with 95 % intervals (Student t), the paired difference, the plots."""
    n = len(metrics["seeds"])
    over = f"mean of {n} seeds [95 % interval]" if n > 1 else f"1 seed ({metrics['seeds'][0]}): no interval"
    lines = [f"peak F1, {over}:"]
    for i, row in enumerate(metrics["folds"]):
        lines.append(f"fold {i}: learn {row['learn_sequence']} -> test {row['test_sequence']}: SNN "
                     f"{interval_text(row['snn'])}, event-density reference {interval_text(row['density'])}")
    summary = metrics["summary"]
    lines.append(f"averaged PR curve: SNN {interval_text(summary['snn'])}, event-density reference "
                 f"{interval_text(summary['density'])}, SNN - reference (paired) {interval_text(summary['difference'])}")
    lines.append(f"PR plot: {metrics['plots']['pr']}")
    montages = metrics["plots"]["montages"]
    lines.extend(f"montage: {m}" for m in montages[:3])
    if len(montages) > 3:
        lines.append(f"... and {len(montages) - 3} more montages (one per seed and fold)")
    return lines
