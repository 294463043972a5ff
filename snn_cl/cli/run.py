"""``snn-cl-run`` (also ``python -m snn_cl``): the main job, a Hydra application over ``configs/``.

Hydra parses the command line and composes the config against its structured schema
(:mod:`snn_cl.config`); :func:`snn_cl.app.run` checks it, builds and labels the sequences
(:mod:`snn_cl.pipeline`) and runs the paper's protocol.  A config that cannot work ends the command
with one line naming its key and exit status 2: a key the schema does not have or any other config
Hydra cannot compose (:func:`main`), or a bad value (:class:`snn_cl.app.ConfigError`).  A multirun
sweep checks every one of its points that way before its first job starts
(:class:`snn_cl.cli.sweep.CheckSweep`, a Hydra callback named in ``configs/config.yaml``), so one bad
point refuses the whole sweep and no job, sequential or parallel, is started or cut short.  A run
folder in use by another process is refused naming that process (exit status 2); a file that cannot
be written (a full disk, a read-only folder) ends the command with one line naming it (exit status 1).

``--help`` prints our groups and options (the ``hydra.help`` template of ``configs/config.yaml``,
filled by :func:`help_groups` and :func:`help_options`); ``--version`` the package's version.  The
package logs through :mod:`logging`; Hydra's ``job_logging`` (``configs/config.yaml``) sends it to the
console and to the run folder's ``app.log``.
"""

from __future__ import annotations

import logging
import os
import re
import sys
from dataclasses import fields, is_dataclass
from pathlib import Path

from snn_cl._optional import MissingDependency, require

log = logging.getLogger(__name__)

#: the config groups a user chooses from, in the order --help lists them, and what each is
GROUPS = {
    "data": "the sequences and folds (vtest-drone, synthetic scenes, your recordings)",
    "model": "the SNN and readout sizes",
    "learner": "the continual rules and their strengths",
    "oracle": "the labeller that gives the readout its targets",
    "eval": "post-processing and matching",
    "baseline": "none (the SNN) or the paper's offline CNN contrast (cnn_*_finetune: also fine-tuned on line)",
    "train_data": "the CNN's offline training set: none (each fold's learning sequence) or a data set from elsewhere",
    "experiment": "a paper experiment (+experiment=NAME: its sweep, seeds and folder)",
    "lambdas": "(lambda_u, lambda_s) pairs (+lambdas=NAME)",
    "preset": "people: the paper's system with the network sized to the people; paper: the paper's exact one",
}


def _exit_config_error(line: str, status: int = 2) -> None:
    print(f"snn-cl-run: {line}", file=sys.stderr)
    sys.exit(status)


def _written_name(path) -> str:
    """A file's own name for a hidden temporary sibling of it (``.name.<pid>.<random>.tmp``)."""
    path = Path(str(path))
    found = re.match(r"^\.(.+)\.\d+\.[0-9a-f]{12}\.", path.name)
    return str(path.with_name(found[1])) if found else str(path)


def os_error_line(exc: OSError) -> str:
    """One line for a file that could not be written or read: the file and the system's reason."""
    where = f"{_written_name(exc.filename)}: " if exc.filename else ""
    return f"{where}{exc.strerror or exc}"


def _os_error_of(exc: BaseException) -> OSError | None:
    """The OSError at the root of ``exc`` (itself, or what it was raised from: Hydra's logging set-up
    turns a folder it cannot write into a ValueError)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, OSError):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


_JOBS_STARTED = []  # set when a job's task function begins: an OSError before it is the run folder's


def _config_dir() -> Path:
    from snn_cl.app import CONFIG_DIR

    return CONFIG_DIR


def _defaults(config_dir: Path) -> dict:
    """``{group: option}`` of ``config.yaml``'s defaults list."""
    import yaml

    chosen = {}
    for entry in yaml.safe_load((config_dir / "config.yaml").read_text()).get("defaults", []):
        if isinstance(entry, dict):
            chosen.update({str(k): str(v) for k, v in entry.items()})
    return chosen


def help_groups(config_dir: Path | None = None) -> str:
    """One line per config group: its options (the YAML files; the structured ``*_schema`` entries that
    Hydra would also list are internal), the default marked ``*``, and what the group is."""
    config_dir = _config_dir() if config_dir is None else config_dir
    defaults = _defaults(config_dir)
    groups = sorted(
        (p for p in config_dir.iterdir() if p.is_dir() and any(p.glob("*.yaml"))),
        key=lambda p: (list(GROUPS).index(p.name) if p.name in GROUPS else len(GROUPS), p.name),
    )
    lines = []
    for folder in groups:
        options = sorted(p.stem for p in folder.glob("*.yaml"))
        shown = ", ".join(f"{o}*" if defaults.get(folder.name) == o else o for o in options)
        what = GROUPS.get(folder.name)
        lines.append(f"  {folder.name}: {shown}" + (f"\n      {what}" if what else ""))
    return "\n".join(lines)


def help_options(config_dir: Path | None = None) -> str:
    """The run settings of ``config.yaml`` (its top-level keys), each with its default and the comment
    that explains it."""
    config_dir = _config_dir() if config_dir is None else config_dir
    lines = []
    for line in (config_dir / "config.yaml").read_text().splitlines():
        match = re.match(r"^([a-z_]+):\s*(\S[^#]*?)?\s*(?:#\s*(.*))?$", line)
        if match and match[1] not in ("defaults", "hydra"):
            key, value, comment = match[1], (match[2] or "").strip(), match[3] or ""
            lines.append(f"  {key}={value}" + (f"\n      {comment}" if comment else ""))
    return "\n".join(lines)


def _register_help_resolvers() -> None:
    from omegaconf import OmegaConf

    # the hydra.help template of configs/config.yaml reads these when --help prints it
    if not OmegaConf.has_resolver("snn_cl_help"):
        table = {"groups": help_groups, "options": help_options}
        OmegaConf.register_new_resolver("snn_cl_help", lambda what: table[what]())


def _task(cfg) -> None:
    from hydra.core.hydra_config import HydraConfig

    from snn_cl._locks import FolderBusyError
    from snn_cl.app import ConfigError, run, summary_lines

    _JOBS_STARTED.append(True)
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        metrics = run(cfg, out_dir)
    except ConfigError as exc:  # one line naming the key, not a traceback; nothing was learned or written
        _exit_config_error(str(exc))
    except FolderBusyError as exc:  # another process runs in this folder: nothing was done
        _exit_config_error(str(exc))
    for line in summary_lines(metrics):
        log.info(line)
    log.info(f"metrics: {out_dir / 'metrics.json'}")


def composition_error_line(exc) -> str:
    """One line for a config Hydra could not compose: a key the schema lacks names the key and the
    nearest one it has (and the config file that holds it); anything else is Hydra's own message on
    one line."""
    from omegaconf.errors import ConfigAttributeError, ConfigKeyError, OmegaConfBaseException

    from snn_cl.config import unknown_key_message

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
    exception is caught here.  Set by the user, it keeps its meaning: the full traceback.  Without
    the ``[app]`` extra the command ends with one line saying how to install it."""
    if "--version" in sys.argv[1:]:
        from snn_cl.cli import version_line

        print(version_line("snn-cl-run"))
        return
    try:
        hydra = require("hydra", "the main job")
        require("yaml", "the main job")
        from hydra.errors import CompactHydraException

        from snn_cl._locks import FolderBusyError
        from snn_cl.app import CONFIG_DIR, ConfigError
    except MissingDependency as exc:
        print(f"snn-cl-run: {exc}", file=sys.stderr)
        sys.exit(1)
    _register_help_resolvers()
    run_main = hydra.main(config_path=str(CONFIG_DIR), config_name="config", version_base="1.3")(_task)
    users_choice = os.environ.get("HYDRA_FULL_ERROR")
    os.environ["HYDRA_FULL_ERROR"] = "1"
    try:
        run_main()
    except CompactHydraException as exc:
        if users_choice is not None:
            raise
        _exit_config_error(composition_error_line(exc))
    except (ConfigError, FolderBusyError) as exc:  # a sweep's point, or a job's own refusal
        if users_choice is not None:
            raise
        _exit_config_error(str(exc))
    except Exception as exc:
        cause = _os_error_of(exc)
        if cause is None or users_choice is not None:
            raise
        if not _JOBS_STARTED:  # Hydra could not make or write the run (or sweep) folder: nothing was done
            _exit_config_error(f"config key hydra.run.dir (or hydra.sweep.dir): {os_error_line(cause)}")
        _exit_config_error(os_error_line(cause), status=1)  # a full disk, a folder turned read-only
    finally:
        if users_choice is None:
            os.environ.pop("HYDRA_FULL_ERROR", None)


if __name__ == "__main__":
    main()
