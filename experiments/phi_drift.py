"""How far the dictionary Phi moves from its initialisation during one learning sequence.

For every (seed, fold) checkpoint of finished ``snn-cl-run`` folders, the learned Phi ``[N, M]``
(N = 1,800 inputs of a 30 x 30 x 2 patch, M = 64 atoms) against the initialisation the same seed
draws (``ContinualDetector(config, seed)``, rebuilt from the run's stored config): per atom the
cosine similarity with its initial atom, the scale ``<phi, phi0> / |phi0|^2`` (the part of the
initial atom that is left: the lambda_2 decay alone would leave ``(1 - eta2 lambda2)^steps``), and
the share of the atom's norm orthogonal to its initial direction (what was learned rather than
decayed).  Printed per fold, and the means over every checkpoint; ``--json`` writes the rows;
``--atoms DIR`` draws, per checkpoint, the first 16 atoms at their initialisation and learned
(``<run>-seed<s>-fold<f>-atoms.png``: ON - OFF weights per pixel, each atom on its own colour scale,
:func:`snn_cl.eval.plots.dictionary_figure`'s rendering).

    python experiments/phi_drift.py RUN [RUN ...] [--json out.json] [--atoms DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from snn_cl.cli.arguments import FINISHED_RUNS_HELP, finished_run


def atoms_figure(phi0, phi1, channels: int, kernel: int, title: str, n: int = 16):
    """Two rows of ``n`` atoms: ``phi0`` (initialisation) over ``phi1`` (learned), both ``[M, N]``."""
    import numpy as np
    from matplotlib.figure import Figure

    fig = Figure(figsize=(n * 0.9, 2.3))
    axes = fig.subplots(2, n)
    for row, (phi, name) in enumerate(((phi0, "init"), (phi1, "learned"))):
        atoms = phi[:n].reshape(-1, channels, kernel, kernel)
        img = atoms[:, -1] - atoms[:, 0] if channels == 2 else atoms.sum(1)
        for k, ax in enumerate(axes[row]):
            ax.set_xticks([])
            ax.set_yticks([])
            v = float(img[k].abs().max()) or 1.0
            ax.imshow(np.asarray(img[k]), cmap="seismic", vmin=-v, vmax=v)
            if k == 0:
                ax.set_ylabel(name, fontsize=8)
    fig.suptitle(title, fontsize=9)
    return fig


def drift(run: Path, atoms_dir: Path | None = None) -> list[dict]:
    import torch

    from snn_cl.app import stored_detector_state
    from snn_cl.learn import ContinualDetector, LearnerConfig

    metrics = json.loads((run / "metrics.json").read_text())
    steps_of = {(r["seed"], r["fold"]): r["learn_stats"].get("steps") for r in metrics["runs"]}
    rows = []
    for seed_row in metrics["per_seed"]:
        seed = seed_row["seed"]
        for fold in range(len(metrics["folds"])):
            checkpoint = run / f"seed{seed}" / f"fold{fold}" / "checkpoint.pt"
            if not checkpoint.is_file():
                continue
            state = stored_detector_state(checkpoint.parent)  # read without running code
            config = LearnerConfig(**state["config"])  # the learner's own config, seed included
            phi0 = ContinualDetector(config).snn.phi.detach().t()  # [M, N]
            phi1 = state["module"]["snn.phi"].t()
            scale = (phi1 * phi0).sum(1) / (phi0 * phi0).sum(1)
            residual = (phi1 - scale[:, None] * phi0).norm(dim=1) / phi1.norm(dim=1)
            cosine = torch.nn.functional.cosine_similarity(phi1, phi0, dim=1)
            steps = steps_of.get((seed, fold))
            if atoms_dir is not None:
                from snn_cl._atomic import atomic_path

                title = f"{run.parent.name}/{run.name} seed {seed} fold {fold}: Phi atoms (ON - OFF), cosine {float(cosine.mean()):.2f}"
                fig = atoms_figure(phi0, phi1, config.in_channels, config.kernel_size, title)
                atoms_dir.mkdir(parents=True, exist_ok=True)
                path = atoms_dir / f"{run.parent.name}-{run.name}-seed{seed}-fold{fold}-atoms.png"
                with atomic_path(path) as tmp:
                    fig.savefig(tmp, format="png", dpi=110)
            rows.append(
                {
                    "run": str(run),
                    "seed": seed,
                    "fold": fold,
                    "norm_start": float(phi0.norm()),
                    "norm_end": float(phi1.norm()),
                    "cosine_mean": float(cosine.mean()),
                    "cosine_min": float(cosine.min()),
                    "scale_mean": float(scale.mean()),
                    "learned_share_mean": float(residual.mean()),
                    "learned_share_max": float(residual.max()),
                    "decay_alone": (1.0 - config.eta2 * config.weight_decay) ** steps if steps else None,
                }
            )
            r = rows[-1]
            print(
                f"{run} seed {seed} fold {fold}: |Phi| {r['norm_start']:.3f} -> {r['norm_end']:.3f}; per atom "
                f"cosine with its initialisation {r['cosine_mean']:.3f} (min {r['cosine_min']:.3f}), initial "
                f"part left {r['scale_mean']:.3f} (decay alone {r['decay_alone'] or float('nan'):.3f}), learned "
                f"share of the norm {r['learned_share_mean']:.3f} (max {r['learned_share_max']:.3f})",
                flush=True,
            )
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", type=finished_run, help=FINISHED_RUNS_HELP)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--atoms", type=Path, default=None, help="a folder for the atoms figures")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    rows = []
    for run in args.runs:
        rows += drift(run, args.atoms)
    if not rows:
        print("phi_drift: no checkpoint found", file=sys.stderr)
        return 2
    for key in ("cosine_mean", "scale_mean", "learned_share_mean"):
        values = [r[key] for r in rows]
        print(
            f"{key}: mean {sum(values) / len(values):.3f} over {len(values)} checkpoints (range {min(values):.3f}-{max(values):.3f})"
        )
    if args.json:
        from snn_cl._atomic import write_json

        write_json(args.json, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
