"""``snn-cl-run``: the main job, a Hydra application over ``configs/``.

Today it streams a DVS sequence (the vtest-drone benchmark by default) through the convolutional
SNN-STDP network of Fig. ``fig1`` with on-line STDP on Phi, logs scalars and images to TensorBoard,
checkpoints atomically (a rerun in the same run dir resumes bit for bit), and writes
``summary.json`` and ``dictionary.png``.  When the readout and the continual learner land it
becomes the paper's learn-on-one / test-on-another protocol.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import hydra
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from ._atomic import atomic_path

CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"


def _save_checkpoint(net, step: int, path: Path) -> None:
    with atomic_path(path) as tmp:
        torch.save({"net": net.state_dict(), "step": step, "torch_rng": torch.get_rng_state()}, tmp)


def load_sequence_from_config(data: DictConfig):
    """The :class:`snn_cl.data.Sequence` a ``data`` config names."""
    if data.kind == "vtest_drone":
        from snn_cl.data import load_vtest_drone

        return load_vtest_drone(int(data.index), cache_dir=data.get("cache_dir"), progress=True)
    if data.kind == "synthetic":
        from snn_cl.data import make_synthetic_sequence

        return make_synthetic_sequence(float(data.duration_s), int(data.n_people), int(data.seed), progress=True)
    if data.kind == "recording":
        from snn_cl.data import Sequence
        from snn_cl.events import read_recording

        return Sequence.from_recording(read_recording(data.path, sort=bool(data.get("sort", False))))
    raise ValueError(f"data.kind must be 'vtest_drone', 'synthetic' or 'recording', got {data.kind!r}")


def build_network(model: DictConfig, height: int, width: int, dt: float = 0.005):
    """The ConvDLBP network and its STDP rule from a ``model`` config, simulated at step ``dt`` (s)."""
    from snn_cl.nn import LIFParameters, PSCParameters, STDPParameters, conv_dlbp

    net = conv_dlbp(
        height=height, width=width, kernel_size=int(model.kernel_size), stride=int(model.stride),
        n_kernels=int(model.n_kernels), eta1=float(model.eta1), init_std=float(model.init_std),
        lateral=str(model.lateral), lif=LIFParameters(tau_mem=float(model.lif.tau_mem), v_th=float(model.lif.v_th), dt=dt),
        psc=PSCParameters(tau_syn=float(model.psc.tau_syn), dt=dt),
    )
    s = model.stdp
    if s.enabled:
        params = STDPParameters(a_plus=float(s.a_plus), a_minus=float(s.a_minus), tau_plus=float(s.tau_plus),
                                tau_minus=float(s.tau_minus), eta=float(s.eta), weight_decay=float(s.weight_decay), dt=dt)
        net.add_phi_stdp(str(s.mode), negative=bool(s.negative), strength=float(s.strength), params=params)
        if net.lateral == "learned":
            net.add_lateral_stdp(eta=float(s.eta))
    return net


def dictionary_figure(phi: torch.Tensor, channels: int, kernel: int, n: int = 32):
    """A matplotlib figure of the first ``n`` atoms of Phi, ON minus OFF weights per pixel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    atoms = phi.detach().cpu().t().reshape(-1, channels, kernel, kernel)
    img = atoms[:, -1] - atoms[:, 0] if channels == 2 else atoms.sum(1)
    n = min(n, img.shape[0])
    cols = 8
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(cols * 1.2, rows * 1.2))
    for k, ax in enumerate(np.atleast_1d(axes).ravel()):
        ax.axis("off")
        if k < n:
            v = float(img[k].abs().max()) or 1.0
            ax.imshow(img[k].numpy(), cmap="seismic", vmin=-v, vmax=v)
    fig.suptitle("Phi atoms (ON - OFF)")
    return fig


def run(cfg: DictConfig, out_dir: Path) -> dict:
    """Run the configured job, writing into ``out_dir``; returns the summary dict."""
    from tqdm.auto import tqdm

    from snn_cl.events import downsample_events
    from snn_cl.events.binning import iter_spike_steps

    torch.manual_seed(int(cfg.seed))
    if cfg.get("threads"):
        # OpenMP threads spin against other processes on a shared machine; 1 thread is then faster
        torch.set_num_threads(int(cfg.threads))
    out_dir.mkdir(parents=True, exist_ok=True)
    seq = load_sequence_from_config(cfg.data)
    factor = int(cfg.data.downsample)
    events, sensor = downsample_events(seq.events, seq.sensor_size, factor) if factor > 1 else (seq.events, seq.sensor_size)
    dt_us = int(cfg.data.dt_us)
    t_start = int(events["t"][0]) if events.size else 0
    n_total = int((int(events["t"][-1]) - t_start) // dt_us + 1) if events.size else 0
    n_steps = n_total if cfg.max_steps is None else min(n_total, int(cfg.max_steps))

    net = build_network(cfg.model, sensor.height, sensor.width, dt=dt_us / 1e6)
    ckpt_path = out_dir / "checkpoint.pt"
    start = 0
    if cfg.resume and ckpt_path.exists():
        ckpt = torch.load(ckpt_path, weights_only=False)
        net.load_state_dict(ckpt["net"])
        start = int(ckpt["step"])
        torch.set_rng_state(ckpt["torch_rng"])
        print(f"resuming {out_dir} at step {start}")

    writer = None
    if cfg.tensorboard:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(log_dir=str(out_dir / "tb"), purge_step=start)

    # sliding window (N_s = 20 steps) of coding activity for the attention-like activity map
    window = torch.zeros(20, *net.coding_spike_map.shape[1:])
    coding_count = error_count = input_count = 0
    t_wall = time.perf_counter()
    # on resume, bin only from the first step not yet run (the step grid stays anchored at t_start)
    resume_t = t_start + start * dt_us
    steps = iter_spike_steps([events[events["t"] >= resume_t]], sensor, dt_us, t_start=resume_t)
    bar = tqdm(total=n_steps, initial=start, desc="SNN-STDP", unit="step", disable=not cfg.progress)
    k = start - 1
    for k, s in enumerate(steps, start=start):
        if k >= n_steps:
            break
        c = net(s.unsqueeze(0))[0]
        window[k % 20] = c.abs()
        n_in = int(s.sum())
        n_c = int(c.abs().sum())
        n_e = int(net.error_spikes.abs().sum()) if net.error_layer else 0
        input_count += n_in
        coding_count += n_c
        error_count += n_e
        bar.update(1)
        if writer is not None and (k + 1) % int(cfg.log_every) == 0:
            writer.add_scalar("input/density", n_in / s.numel(), k)
            writer.add_scalar("coding/spikes_per_neuron", n_c / c.numel(), k)
            writer.add_scalar("error/spikes_per_neuron", n_e / (net.n_patches * net.n_inputs), k)
            writer.add_scalar("phi/frobenius", float(net.phi.norm()), k)
        if writer is not None and (k + 1) % int(cfg.image_every) == 0:
            ev = s.float()
            writer.add_image("input/events", torch.stack([ev[1], torch.zeros_like(ev[0]), ev[0]]), k)
            act = window.mean(0).sum(0, keepdim=True)
            writer.add_image("coding/activity", act / act.max().clamp_min(1e-9), k)
            writer.add_figure("phi/atoms", dictionary_figure(net.phi, net.in_channels, net.kernel_size), k)
        if (k + 1) % int(cfg.checkpoint_every) == 0:
            _save_checkpoint(net, k + 1, ckpt_path)
    bar.close()
    done = max(start, min(n_steps, k + 1))
    wall = time.perf_counter() - t_wall
    simulated = (done - start) * dt_us / 1e6
    _save_checkpoint(net, done, ckpt_path)
    fig = dictionary_figure(net.phi, net.in_channels, net.kernel_size)
    with atomic_path(out_dir / "dictionary.png") as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    import matplotlib.pyplot as plt

    plt.close(fig)
    summary = {
        "sequence": seq.name,
        "sensor": [sensor.width, sensor.height],
        "steps": done,
        "steps_this_run": done - start,
        "simulated_s": simulated,
        "wall_s": wall,
        "real_time_factor": simulated / wall if wall > 0 else None,
        "input_density": input_count / max(1, (done - start) * 2 * sensor.width * sensor.height),
        "coding_spikes_per_neuron_step": coding_count / max(1, (done - start) * net.n_patches * net.n_kernels),
        "error_spikes_per_neuron_step": error_count / max(1, (done - start) * net.n_patches * net.n_inputs),
        "config": OmegaConf.to_container(cfg, resolve=True),
    }
    with atomic_path(out_dir / "summary.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2))
    if writer is not None:
        writer.close()
    return summary


@hydra.main(config_path=str(CONFIG_DIR), config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig

    out_dir = Path(HydraConfig.get().runtime.output_dir)
    summary = run(cfg, out_dir)
    print(json.dumps({k: v for k, v in summary.items() if k != "config"}, indent=2))


if __name__ == "__main__":
    main()
