"""A multirun sweep checked whole before its first job: :class:`CheckSweep`, a Hydra callback named in
``configs/config.yaml`` (``hydra.callbacks.check_sweep``).

Hydra imports this module only when it sets up its callbacks, so the package's other commands do not
need Hydra (the ``[app]`` extra)."""

from __future__ import annotations

import sys

from hydra.experimental.callback import Callback
from omegaconf import DictConfig


def sweep_points(config: DictConfig) -> list[list[str]] | None:
    """The override lists of every job a multirun of ``config`` would launch, as Hydra's basic
    sweeper makes them (``hydra.sweeper.params`` and the command line's sweeps, their product);
    None for another sweeper (one that chooses its points as it goes: each job checks its own)."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    target = str(config.hydra.sweeper.get("_target_", ""))
    if not target.endswith("BasicSweeper"):
        return None
    params = [f"{k}={v}" for k, v in (config.hydra.sweeper.get("params") or {}).items()]
    overrides = OverridesParser.create().parse_overrides([*params, *config.hydra.overrides.task])
    return [list(job) for batch in BasicSweeper.split_arguments(overrides, None) for job in batch]


class CheckSweep(Callback):
    """Hydra callback: before a multirun launches anything, compose every job's config as the
    sweeper will and check it as the job would (:func:`snn_cl.app.check_config`, and each distinct
    oracle built once); a point that cannot work refuses the whole sweep in one line naming it.

    Hydra turns a callback's exception into a warning and goes on, so the refusal is the exit
    itself (``SystemExit``, status 2), before the sweeper launches anything."""

    def on_multirun_start(self, config: DictConfig, **kwargs) -> None:
        from hydra.core.global_hydra import GlobalHydra
        from omegaconf import open_dict

        from snn_cl.app import ConfigError, check_config, check_oracle

        points = sweep_points(config)
        if not points:
            return
        loader = GlobalHydra.instance().config_loader()
        oracles, swept = set(), _swept(points)
        for number, point in enumerate(points):
            job = loader.load_sweep_config(config, point)
            with open_dict(job):
                del job["hydra"]  # what the job's task function gets
            try:
                check_config(job)
                choice = repr(_plain_oracle(job))
                if choice not in oracles:
                    check_oracle(job)
                    oracles.add(choice)
            except ConfigError as exc:
                where = " ".join(o for o in point if o.partition("=")[0].lstrip("+~") in swept) or " ".join(point)
                print(
                    f"snn-cl-run: sweep job {number} of {len(points)} ({where}): {exc}; no job was started",
                    file=sys.stderr,
                )
                sys.exit(2)


def _plain_oracle(job: DictConfig):
    from omegaconf import OmegaConf

    return OmegaConf.to_container(job.oracle, resolve=True)


def _swept(points: list[list[str]]) -> set[str]:
    """The keys whose value differs between the sweep's points."""
    values: dict[str, set] = {}
    for point in points:
        for override in point:
            key, _, value = override.partition("=")
            values.setdefault(key.lstrip("+~"), set()).add(value)
    return {key for key, seen in values.items() if len(seen) > 1}
