"""``snn-cl-run`` (also ``python -m snn_cl``): the main job, a Hydra application over ``configs/``.

Hydra parses the command line and composes the config; :func:`snn_cl.app.run` checks it, builds and
labels the sequences (:mod:`snn_cl.pipeline`) and runs the paper's protocol.  A bad config value
ends the command with one line naming its key and exit status 2.
"""
from __future__ import annotations

import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig

from snn_cl.app import CONFIG_DIR, ConfigError, run, summary_lines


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
