"""Where does the attention of a finished run go: on people's events, or on the background's?

Under the drone's ego-motion the static street (poles, the tripod, the kerb) emits events as much as
the walkers do; a detector that learned "where people are" answers more to the events inside the
oracle's boxes than to the events outside them.  For every test label frame of a run's folds
(``seed<s>/fold<i>/test.npz``), with the event mask of that frame's window (the pixels of the
event-density reference above zero):

* ``person``: mean attention on event pixels inside the boxes;
* ``background``: mean attention on event pixels outside the boxes;
* ``quiet``: mean attention on pixels outside the boxes with no event;
* ``selectivity = person / background`` (scale-free: 1 = the map answers people's events and the
  background's alike), and the same figure of the event-density reference (events per pixel) and of
  that reference brought to the SNN's grid (events averaged over each cell's receptive field, back to
  pixels as the attention map is: ``grid_density``, ``snn_cl.labels.maps.through_grid``), which
  separates what the grid's resolution costs from what the learning adds;
* the selectivity by ego-motion: frames split into thirds by the share of background pixels with
  events (the pans and zooms that make the street flash).

Per run (one seed, three folds pooled: the mean of the per-frame figures), then per group the seed
mean with its 95 % interval, and with ``--b`` the paired differences b − a on the seeds both hold
(the paper: negative STDP for the unsupervised part gives "an opposite weight-steering force to the
positive STDP rule used for the supervised contribution, preventing the over-fitting of the system
to structures in the environment", hence fewer false alarms than positive STDP).

    python experiments/background_response.py --a results/<negative runs>/* --b /work/runs/<positive>/* \
        --names negative positive [--out F.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from snn_cl.cli.arguments import finished_run

FIGURES = ("person", "background", "quiet", "selectivity", "density_selectivity", "grid_density_selectivity")
THIRDS = ("still", "moving", "fast")
# what summarise() pools per group: the figures over all frames, then the selectivities per ego-motion third
SUMMARY_KEYS = (
    *FIGURES,
    *(f"{k}_{t}" for k in ("selectivity", "density_selectivity", "grid_density_selectivity") for t in THIRDS),
)


def frame_figures(
    attention: np.ndarray, density: np.ndarray, inside: np.ndarray, grid_density: np.ndarray | None = None
) -> dict[str, np.ndarray]:
    """Per frame ``[F]`` arrays of the figures above from ``[F, H, W]`` maps and the boxes' mask."""
    events = density > 0
    person_px, background_px, quiet_px = events & inside, events & ~inside, ~events & ~inside

    def mean(values, mask):
        n = mask.sum(axis=(1, 2))
        return np.divide((values * mask).sum(axis=(1, 2)), n, out=np.full(len(n), np.nan), where=n > 0)

    out = {
        "person": mean(attention, person_px),
        "background": mean(attention, background_px),
        "quiet": mean(attention, quiet_px),
        "density_person": mean(density, person_px),
        "density_background": mean(density, background_px),
        "background_event_share": background_px.sum(axis=(1, 2)) / np.maximum((~inside).sum(axis=(1, 2)), 1),
    }
    with np.errstate(divide="ignore", invalid="ignore"):
        out["selectivity"] = out["person"] / out["background"]
        out["density_selectivity"] = out["density_person"] / out["density_background"]
        if grid_density is not None:
            out["grid_density_selectivity"] = mean(grid_density, person_px) / mean(grid_density, background_px)
    return out


def run_figures(run: Path) -> dict[int, dict]:
    """``{seed: {figure: value}}`` for a run folder, its folds' label frames pooled."""
    from snn_cl.eval import boxes_mask
    from snn_cl.labels.maps import through_grid
    from snn_cl.learn.protocol import load_test

    metrics = json.loads((run / "metrics.json").read_text())
    geometry = str(metrics["config"]["learner"].get("label_geometry", "receptive"))
    model = metrics["config"]["model"]
    out = {}
    for seed in metrics["seeds"]:
        frames = []
        for fold in range(len(metrics["config"]["data"]["folds"])):
            file = run / f"seed{seed}" / f"fold{fold}" / "test.npz"
            if not file.is_file():
                raise FileNotFoundError(f"{file}: no test maps (was the run finished, and kept with its maps?)")
            test = load_test(file)
            inside = boxes_mask(test.boxes, tuple(test.attention.shape[1:]))
            grid = through_grid(test.density, int(model["kernel_size"]), int(model["stride"]), geometry)
            frames.append(frame_figures(test.attention, test.density, inside, grid))
        pooled = {k: np.concatenate([f[k] for f in frames]) for k in frames[0]}
        row = {k: float(np.nanmean(pooled[k])) for k in FIGURES}
        cut = np.nanquantile(pooled["background_event_share"], [1 / 3, 2 / 3])
        third = np.digitize(pooled["background_event_share"], cut)
        for i, name in enumerate(THIRDS):
            row[f"selectivity_{name}"] = float(np.nanmean(pooled["selectivity"][third == i]))
            for k in ("density_selectivity", "grid_density_selectivity"):
                row[f"{k}_{name}"] = float(np.nanmean(pooled[k][third == i]))
        row["background_event_share_cuts"] = [float(c) for c in cut]
        out[int(seed)] = row
    return out


def group_figures(runs: list[Path]) -> dict[int, dict]:
    seeds: dict[int, dict] = {}
    for run in runs:
        for seed, row in run_figures(run).items():
            if seed in seeds:
                raise ValueError(f"{run}: seed {seed} is held by two runs of one group")
            seeds[seed] = row
    return seeds


def summarise(a: dict[int, dict], b: dict[int, dict] | None, names=("a", "b")) -> dict:
    from snn_cl.eval.stats import interval_text, mean_interval, paired_difference

    result = {"groups": {}, "difference": {}}
    for name, group in zip(names, (a, b)):
        if group is None:
            continue
        result["groups"][name] = {"seeds": sorted(group)}
        for k in SUMMARY_KEYS:
            summary = mean_interval([group[s][k] for s in sorted(group)]).as_dict()
            result["groups"][name][k] = summary
            print(f"{name} {k}: {interval_text(summary)}")
    if b is not None:
        shared = sorted(set(a) & set(b))
        result["difference"]["seeds"] = shared
        if not shared:
            # two settings run on other seeds (e.g. two data sets): each group stands on its own
            print(f"{names[1]} - {names[0]}: no seed in both groups, no paired difference")
        else:
            for k in SUMMARY_KEYS:
                d = paired_difference([b[s][k] for s in shared], [a[s][k] for s in shared]).as_dict()
                result["difference"][k] = d
                print(f"{names[1]} - {names[0]} {k} (paired, n = {len(shared)}): {interval_text(d)}")
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--a", nargs="+", type=finished_run, required=True, help="run folders of the first setting")
    parser.add_argument("--b", nargs="+", type=finished_run, help="run folders of the second setting (paired by seed)")
    parser.add_argument("--names", nargs="+", default=["a", "b"], help="the groups' names (one or two)")
    parser.add_argument("--out", type=Path, help="write the figures as JSON")
    args = parser.parse_args(argv)
    if len(args.names) > 2:
        parser.error(f"--names: expected one or two names, got {len(args.names)}")
    names = (*args.names, "b")[:2]
    try:
        a = group_figures(args.a)
        b = group_figures(args.b) if args.b else None
    except (FileNotFoundError, ValueError, KeyError) as exc:
        print(f"background_response: {exc}", file=sys.stderr)
        return 2
    result = summarise(a, b, names)
    result["per_seed"] = {names[0]: a, **({names[1]: b} if b else {})}
    if args.out:
        from snn_cl._atomic import write_json

        write_json(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
