"""``snn-cl-run`` (also ``python -m snn_cl``): the main job, a Hydra application over ``configs/``.

It turns the config groups into objects and runs the paper's protocol
(:func:`snn_cl.learn.protocol.run_protocol`): for each fold, a fresh continual learner learns once
over one sequence with on-line oracle labels and is tested on another; the SNN's attention maps and
the event-density reference are scored by threshold + DBSCAN. Groups: ``data`` (vtest_drone,
synthetic, recording), ``model`` (the SNN and readout sizes), ``learner`` (the continual rules and
their strengths), ``oracle`` (the labeller), ``eval`` (post-processing and matching). Every value
is checked before any work; a bad one fails with a message naming its key.
"""
from __future__ import annotations

import json
from pathlib import Path

import hydra
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"

# LearnerConfig field -> config key
_MODEL_KEYS = {"kernel_size": "model.kernel_size", "stride": "model.stride", "n_kernels": "model.n_kernels",
               "eta1": "model.eta1", "init_std": "model.init_std", "tau_mem": "model.lif.tau_mem",
               "v_th": "model.lif.v_th", "tau_syn": "model.psc.tau_syn", "readout_kernel": "model.readout_kernel",
               "window_steps": "model.window_steps", "fused": "model.fused",
               "sparse_kernels": "model.sparse_kernels"}
_LEARNER_FIELDS = ("lambda_u", "lambda_s", "unsupervised", "stdp_mode", "gamma", "theta_th", "lr", "td_loss",
                   "v_gain", "readout_every", "scaler_momentum", "scaler_adapts_in_eval", "label_geometry", "eta2",
                   "weight_decay", "decay_mode", "a_plus", "a_minus", "tau_plus", "tau_minus", "freeze_phi")
_KEYS = {**_MODEL_KEYS, **{f: f"learner.{f}" for f in _LEARNER_FIELDS}, "seed": "seed", "dt": "data.dt_us",
         "height": "data (input height)", "width": "data (input width)"}


class ConfigError(ValueError):
    """A config value that cannot work; the message names its key."""


def _input_size(data: DictConfig) -> tuple[int, int] | None:
    """(H, W) of the network input for data whose sensor is known without reading it."""
    factor = int(data.downsample)
    if data.kind == "vtest_drone":
        return 260 // factor, 346 // factor
    if data.kind == "synthetic":
        from snn_cl.data.synthetic import SyntheticParams

        p = SyntheticParams()
        return p.sensor_height // factor, p.sensor_width // factor
    return None


def learner_config(cfg: DictConfig, input_size: tuple[int, int]):
    """The :class:`~snn_cl.learn.LearnerConfig` of a run; a bad value raises :class:`ConfigError` naming its key."""
    from snn_cl.learn import LearnerConfig

    values = {f: OmegaConf.select(cfg, key) for f, key in _MODEL_KEYS.items()}
    values.update({f: cfg.learner[f] for f in _LEARNER_FIELDS})
    values.update(seed=int(cfg.seed), dt=int(cfg.data.dt_us) / 1e6, height=int(input_size[0]),
                  width=int(input_size[1]))
    try:
        return LearnerConfig(**values)
    except ValueError as exc:
        text = str(exc)
        for field_name, key in sorted(_KEYS.items(), key=lambda kv: -len(kv[0])):
            if f"LearnerConfig.{field_name} " in text:
                raise ConfigError(f"config key {key}: {text}") from None
        raise ConfigError(f"config: {text}") from None


def check_config(cfg: DictConfig) -> None:
    """Refuse, before any work, values that cannot work (naming the key)."""
    from snn_cl.labels.registry import oracle_names

    data = cfg.data
    if data.kind not in ("vtest_drone", "synthetic", "recording"):
        raise ConfigError(f"config key data.kind: expected vtest_drone, synthetic or recording, got {data.kind!r}")
    for key in ("downsample", "dt_us"):
        value = data[key]
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ConfigError(f"config key data.{key}: expected an integer >= 1, got {value!r}")
    sequences = list(data.sequences)
    if not sequences:
        raise ConfigError("config key data.sequences: expected at least one sequence")
    for i, fold in enumerate(data.folds):
        if len(fold) != 2 or any(not isinstance(k, int) or not 0 <= k < len(sequences) for k in fold):
            raise ConfigError(f"config key data.folds[{i}]: expected [learn, test] indices into data.sequences "
                              f"(0..{len(sequences) - 1}), got {list(fold)!r}")
    if data.kind == "vtest_drone":
        if any(s not in (0, 1, 2) for s in sequences):
            raise ConfigError(f"config key data.sequences: vtest-drone has sequences 0, 1, 2, got {sequences!r}")
        if data.emulator not in ("davis346", "textbook"):
            raise ConfigError(f"config key data.emulator: expected davis346 or textbook, got {data.emulator!r}")
    if data.kind == "synthetic" and not float(data.duration_s) > 0:
        raise ConfigError(f"config key data.duration_s: expected a duration > 0 s, got {data.duration_s!r}")
    if cfg.oracle.name not in oracle_names():
        raise ConfigError(f"config key oracle.name: unknown oracle {cfg.oracle.name!r}; expected one of "
                          f"{oracle_names()}")
    ev = cfg.eval
    if not float(ev.eps) > 0:
        raise ConfigError(f"config key eval.eps: expected eps > 0, got {ev.eps!r}")
    if not (isinstance(ev.min_samples, int) and ev.min_samples >= 1):
        raise ConfigError(f"config key eval.min_samples: expected an integer >= 1, got {ev.min_samples!r}")
    if not (isinstance(ev.n_thresholds, int) and ev.n_thresholds >= 2):
        raise ConfigError(f"config key eval.n_thresholds: expected an integer >= 2, got {ev.n_thresholds!r}")
    if ev.match_method not in ("centroid", "iou"):
        raise ConfigError(f"config key eval.match_method: expected centroid or iou, got {ev.match_method!r}")
    if ev.assignment not in ("greedy", "optimal"):
        raise ConfigError(f"config key eval.assignment: expected greedy or optimal, got {ev.assignment!r}")
    if ev.label_source not in ("auto", "oracle", "ground_truth"):
        raise ConfigError(f"config key eval.label_source: expected auto, oracle or ground_truth, got "
                          f"{ev.label_source!r}")
    for key in ("log_every", "image_every", "checkpoint_every"):
        if not (isinstance(cfg[key], int) and cfg[key] >= 1):
            raise ConfigError(f"config key {key}: expected an integer >= 1, got {cfg[key]!r}")
    if cfg.threads is not None and not (isinstance(cfg.threads, int) and cfg.threads >= 1):
        raise ConfigError(f"config key threads: expected null or an integer >= 1, got {cfg.threads!r}")
    if not (isinstance(cfg.prepare_workers, int) and cfg.prepare_workers >= 1):
        raise ConfigError(f"config key prepare_workers: expected an integer >= 1, got {cfg.prepare_workers!r}")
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
            def load(index=int(item)):
                from snn_cl.data import VtestDroneParams, load_vtest_drone
                from snn_cl.events.emulator import EmulatorParams

                params = VtestDroneParams() if data.emulator == "davis346" else VtestDroneParams(emulator=EmulatorParams())
                return load_vtest_drone(index, cache_dir=data.get("cache_dir"), params=params, progress=progress,
                                        oracle=oracle())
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
    from snn_cl.learn import ContinualDetector, EvalSettings, run_protocol

    check_config(cfg)
    if cfg.get("threads"):
        torch.set_num_threads(int(cfg.threads))
    torch.manual_seed(int(cfg.seed))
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
    settings = EvalSettings(float(ev.eps), int(ev.min_samples), int(ev.n_thresholds), str(ev.match_method),
                            str(ev.assignment))
    return run_protocol(
        loaders, [tuple(f) for f in cfg.data.folds], lambda: ContinualDetector(learner), out_dir,
        settings=settings, downsample=int(cfg.data.downsample), dt_us=int(cfg.data.dt_us),
        label_source=str(ev.label_source), progress=bool(cfg.progress), tensorboard=bool(cfg.tensorboard),
        checkpoint_every=int(cfg.checkpoint_every), max_steps=cfg.max_steps, log_every=int(cfg.log_every),
        image_every=int(cfg.image_every), config=OmegaConf.to_container(cfg, resolve=True),
        seeds={"seed": int(cfg.seed), "sequences": list(cfg.data.sequences)},
    )


def dictionary_figure(phi: torch.Tensor, channels: int, kernel: int, n: int = 32):
    """A matplotlib figure of the first ``n`` atoms of Phi, ON minus OFF weights per pixel."""
    from matplotlib.figure import Figure

    atoms = phi.detach().cpu().t().reshape(-1, channels, kernel, kernel)
    img = atoms[:, -1] - atoms[:, 0] if channels == 2 else atoms.sum(1)
    n = min(n, img.shape[0])
    cols = 8
    rows = (n + cols - 1) // cols
    fig = Figure(figsize=(cols * 1.2, rows * 1.2))
    axes = fig.subplots(rows, cols)
    for k, ax in enumerate(np.atleast_1d(axes).ravel()):
        ax.axis("off")
        if k < n:
            v = float(img[k].abs().max()) or 1.0
            ax.imshow(img[k].numpy(), cmap="seismic", vmin=-v, vmax=v)
    fig.suptitle("Phi atoms (ON - OFF)")
    return fig


def summary_lines(metrics: dict) -> list[str]:
    """What the main job prints: peak F1 per fold and averaged, SNN and reference, and the plots."""
    lines = []
    for i, row in enumerate(metrics["folds"]):
        lines.append(f"fold {i}: learn {row['learn_sequence']} -> test {row['test_sequence']}: peak F1 SNN "
                     f"{row['snn_peak_f1']:.3f}, event-density reference {row['density_peak_f1']:.3f}")
    lines.append(f"averaged PR curve: peak F1 SNN {metrics['snn_peak_f1']:.3f}, event-density reference "
                 f"{metrics['density_peak_f1']:.3f}")
    lines.append(f"PR plot: {metrics['plots']['pr']}")
    lines.extend(f"montage: {m}" for m in metrics["plots"]["montages"])
    return lines


@hydra.main(config_path=str(CONFIG_DIR), config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig

    out_dir = Path(HydraConfig.get().runtime.output_dir)
    metrics = run(cfg, out_dir)
    print("\n".join(summary_lines(metrics)))
    print(f"metrics: {out_dir / 'metrics.json'}")


if __name__ == "__main__":
    main()
