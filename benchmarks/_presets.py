"""The learner configuration of a preset, composed as the app composes it (``snn-cl-run preset=NAME``).

The benchmarks time the network a user gets: ``people`` (the default preset, kernel 10 / stride 3 /
readout 5) or ``paper`` (kernel 30 / stride 5 / readout 12), on the vtest-drone input size.
"""

from __future__ import annotations

PRESETS = ("people", "paper")
INPUT_SIZE = (130, 173)  # (H, W): vtest-drone's 346 x 260 halved


def preset_config(name: str = "people", input_size=INPUT_SIZE, seed: int = 0, **overrides):
    """The :class:`~snn_cl.learn.LearnerConfig` that ``snn-cl-run preset=NAME`` builds for ``seed``."""
    from hydra import compose, initialize_config_dir

    from snn_cl.app import CONFIG_DIR, learner_config
    from snn_cl.learn import LearnerConfig

    if name not in PRESETS:
        raise SystemExit(f"--preset: expected one of {', '.join(PRESETS)}, got {name!r}")
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=[f"preset={name}"])
    config = learner_config(cfg, input_size, seed=seed)
    return LearnerConfig(**{**config.to_dict(), **overrides}) if overrides else config


def describe(config) -> str:
    """One line: the network's sizes."""
    from snn_cl.nn import patch_grid

    dx, dy = patch_grid(config.height, config.width, config.kernel_size, config.stride)
    n = config.in_channels * config.kernel_size**2
    return (
        f"kernel {config.kernel_size}, stride {config.stride}, readout {config.readout_kernel}: "
        f"{dx} x {dy} = {dx * dy} patches of N = {n} inputs, M = {config.n_kernels}"
    )
