"""``snn-cl-run`` (also ``python -m snn_cl``): the main job, a Hydra application over ``configs/``.

Hydra parses the command line and composes the config against its structured schema
(:mod:`snn_cl.config`); :func:`snn_cl.app.run` checks it, builds and labels the sequences
(:mod:`snn_cl.pipeline`) and runs the paper's protocol.  A config that cannot work ends the command
with one line naming its key and exit status 2: a key the schema does not have or any other config
Hydra cannot compose (:func:`main`), or a bad value (:class:`snn_cl.app.ConfigError`).
"""

from __future__ import annotations

import os
import re
import sys
from dataclasses import fields, is_dataclass
from pathlib import Path

import hydra
from hydra.errors import CompactHydraException
from omegaconf import DictConfig
from omegaconf.errors import ConfigAttributeError, ConfigKeyError, OmegaConfBaseException

from snn_cl.app import CONFIG_DIR, ConfigError, run, summary_lines
from snn_cl.config import unknown_key_message


def _exit_config_error(line: str) -> None:
    print(f"snn-cl-run: {line}", file=sys.stderr)
    sys.exit(2)


@hydra.main(config_path=str(CONFIG_DIR), config_name="config", version_base="1.3")
def _run_main(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig

    out_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        metrics = run(cfg, out_dir)
    except ConfigError as exc:  # one line naming the key, not a traceback; nothing was learned or written
        _exit_config_error(str(exc))
    print("\n".join(summary_lines(metrics)))
    print(f"metrics: {out_dir / 'metrics.json'}")


def composition_error_line(exc: CompactHydraException) -> str:
    """One line for a config Hydra could not compose: a key the schema lacks names the key and the
    nearest one it has (and the config file that holds it); anything else is Hydra's own message on
    one line."""
    cause = exc.__cause__ or exc.__context__  # a config file's error is the context, an override's the cause
    where = re.match(r"In '([^']+)': \w+ raised while composing", str(exc))
    in_file = f" in {where[1]}" if where else ""
    if isinstance(cause, (ConfigKeyError, ConfigAttributeError)) and cause.full_key and is_dataclass(cause.object_type):
        return unknown_key_message(cause.full_key, [f.name for f in fields(cause.object_type)]) + in_file
    if isinstance(cause, OmegaConfBaseException) and cause.full_key:
        return f"config key {cause.full_key}: {' '.join(str(cause.msg).splitlines()[0].split())}{in_file}"
    # the search path Hydra appends to a missing group option says nothing about the mistake
    return "config: " + " ".join(str(exc).split("Config search path:")[0].split())


def main() -> None:
    """Hydra's main, except that a config Hydra cannot compose ends with one line and exit status 2.

    Hydra reports such an error itself over several lines with exit status 1, unless
    ``HYDRA_FULL_ERROR`` is set, when it raises the exception; so it is set for the call and the
    exception is caught here.  Set by the user, it keeps its meaning: the full traceback."""
    users_choice = os.environ.get("HYDRA_FULL_ERROR")
    os.environ["HYDRA_FULL_ERROR"] = "1"
    try:
        _run_main()
    except CompactHydraException as exc:
        if users_choice is not None:
            raise
        _exit_config_error(composition_error_line(exc))
    finally:
        if users_choice is None:
            os.environ.pop("HYDRA_FULL_ERROR", None)


if __name__ == "__main__":
    main()
