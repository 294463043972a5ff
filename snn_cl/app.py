"""``snn-cl-run`` (also ``python -m snn_cl``): the main job, a Hydra application over ``configs/``.

It turns the config groups into objects and runs the paper's protocol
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

import sys
from pathlib import Path

import hydra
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


def make_oracle_from_config(oracle: DictConfig):
    from snn_cl.labels.registry import make_oracle

    params = OmegaConf.to_container(oracle.params, resolve=True) if oracle.get("params") else {}
    tile = OmegaConf.to_container(oracle.tile, resolve=True) if isinstance(oracle.get("tile"), DictConfig) \
        else oracle.get("tile")
    return make_oracle(str(oracle.name), tile=tile, **params)


def sequence_loaders(cfg: DictConfig) -> dict:
    """``{index: callable}`` building (or loading from the caches) each sequence of ``data.sequences``, labelled."""
    data = cfg.data
    progress = bool(cfg.progress)

    def oracle():
        return make_oracle_from_config(cfg.oracle)

    loaders = {}
    for i, item in enumerate(data.sequences):
        if data.kind == "vtest_drone":
            trajectories = data.get("trajectory_seeds")

            def load(index=int(item), trajectory=None if trajectories is None else int(trajectories[i])):
                from snn_cl.data import VtestDroneParams, load_vtest_drone
                from snn_cl.events.emulator import EmulatorParams

                params = VtestDroneParams() if data.emulator == "davis346" else VtestDroneParams(emulator=EmulatorParams())
                return load_vtest_drone(index, cache_dir=data.get("cache_dir"), params=params, progress=progress,
                                        oracle=oracle(), trajectory_seed=trajectory)
        elif data.kind == "synthetic":
            def load(seed=int(item)):
                from snn_cl.data import make_synthetic_sequence
                from snn_cl.labels.labelling import label_sequence

                seq = make_synthetic_sequence(float(data.duration_s), int(data.n_people), seed, progress=progress)
                return label_sequence(seq, oracle(), progress=progress)
        else:
            def load(path=str(item)):
                from snn_cl.data import Sequence, load_sequence
                from snn_cl.events import read_recording
                from snn_cl.labels.labelling import label_sequence

                seq = load_sequence(path) if Path(path).is_dir() else Sequence.from_recording(
                    read_recording(path, sort=bool(data.get("sort", False))))
                return label_sequence(seq, oracle(), progress=progress)
        loaders[i] = load
    return loaders


def _prepare_sequence(config: dict, index: int):
    """Worker process of :func:`prepare_sequences`: build (or load) and label one sequence, one thread."""
    import cv2

    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    cfg = OmegaConf.create(config)
    cfg.progress = False
    return sequence_loaders(cfg)[index]()


def prepare_sequences(cfg: DictConfig, loaders: dict) -> dict:
    """Build (or load) and label the sequences in ``cfg.prepare_workers`` processes at once.

    A vtest-drone build (optical flow, emulator) keeps ~1.3 cores busy and the oracle ~1.6, each with
    idle stretches; one single-threaded process per sequence fills both cores (docs/eval.md has the
    measured first run). The sequences are the same as built one after another (builds and labels
    are deterministic and land in the same caches; tested). ``prepare_workers: 1`` keeps the lazy
    loaders (a fold loads its sequence when it first needs it). Returns loaders that hand out the
    prepared sequences.
    """
    import multiprocessing

    workers = min(int(cfg.prepare_workers), len(loaders))
    # inside a launcher's worker process (joblib's loky, ...) the launcher already runs jobs in
    # parallel, and its start method need not be one a child can use: load lazily there
    if workers <= 1 or multiprocessing.parent_process() is not None:
        return loaders
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from tqdm.auto import tqdm

    from snn_cl.assets import asset_path

    # the assets once, here: workers fetching the same missing file at once would race
    if cfg.data.kind == "vtest_drone":
        asset_path("vtest.avi")
    make_oracle_from_config(cfg.oracle)
    config = OmegaConf.to_container(cfg, resolve=True)
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(_prepare_sequence, config, key): key for key in loaders}
        bar = tqdm(as_completed(futures), total=len(futures), disable=not bool(cfg.progress), unit="sequence",
                   desc=f"building and labelling {len(futures)} sequences ({workers} processes)")
        prepared = {futures[f]: f.result() for f in bar}
    return {key: (lambda seq=prepared[key]: seq) for key in loaders}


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
        from snn_cl.nn import _fused

        _fused.prebuild()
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


@hydra.main(config_path=str(CONFIG_DIR), config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig

    out_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        metrics = run(cfg, out_dir)
    except ConfigError as exc:  # one line naming the key, not a traceback; nothing was learned or written
        print(f"snn-cl-run: {exc}", file=sys.stderr)
        sys.exit(2)
    print("\n".join(summary_lines(metrics)))
    print(f"metrics: {out_dir / 'metrics.json'}")


if __name__ == "__main__":
    main()
