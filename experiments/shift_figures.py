"""Every contender on every protocol, from finished runs: peak F1 with 95 % intervals, SNN - CNN-DVS, false alarms.

    python experiments/shift_figures.py results/<folder> [results/<other> ...] [--json out.json]

Reads every ``metrics.json`` under the folders (``snn-cl-run`` runs of ``+experiment=scene_shift``,
``scene_shift_reverse``, ``sensor_shift``, ``false_alarms``, or any others) and groups them by
**test setting** (the run's ``data`` section: what the detectors are tested on, and where the SNN
learns) and **contender**: the SNN by its network (``preset=people``: the 10-px kernel at stride 3;
``preset=paper``: 30 px at stride 5; else its sizes), a CNN by its modality, whether it was
fine-tuned on line, and where it was trained offline (the fold's own learning sequence, or
``train_data``).  An SNN run belongs to every protocol of its test setting (it learns on the spot;
``train_data`` is the CNNs' alone).

Per test setting it prints each contender's 3-fold peak F1 (mean over seeds [95 % Student-t
interval], the seeds), its false alarms per frame on the recording without people where the runs had
one (``negatives``: each detector at its peak threshold on the test folds), the references that learn
nothing (the same for every run of a test setting and window), and for each SNN against each CNN-DVS:
the difference of the means with Welch's interval (the two detectors' seeds share nothing), the
paired difference over the seeds both ran, and the relative difference (SNN - CNN-DVS) / CNN-DVS
beside the paper's +19 %.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

from snn_cl.eval.registry import contender_key

PAPER_CLAIM = 0.19  # "the SNN beats CNN-DVS by +19 %" peak F1 (sec. expres, Fig. comparefin)


def test_setting(config: dict) -> str:
    """A short name of what a run was tested on (its ``data`` section)."""
    data = config.get("data", {})
    kind = data.get("kind", "?")
    if kind == "vtest_drone":
        parts = ["vtest-drone"]
        if data.get("emulator", "davis346") != "davis346":
            parts.append(f"emulator={data['emulator']}")
        if data.get("trajectory_seeds") is not None:
            parts.append(f"trajectories={data['trajectory_seeds']}")
        if list(data.get("zoom_range", [1.1, 1.8])) != [1.1, 1.8]:
            parts.append(f"zoom={data['zoom_range']}")
        if [list(f) for f in data.get("folds", [])] != [[0, 1], [1, 2], [2, 0]]:
            parts.append(f"folds={[list(f) for f in data['folds']]}")  # a part of the protocol: not pooled with it
        return " ".join(parts)
    if kind == "synthetic":
        return (
            f"synthetic {data.get('duration_s')} s x {len(data.get('sequences', []))}, {data.get('n_people')} person(s)"
        )
    return f"{kind} {data.get('sequences')}"


def contender(metrics: dict) -> str:
    """The detector of a run, with where it learned."""
    config = metrics.get("config", {})
    detector = metrics.get("detector", "snn")
    if detector == "snn":
        model = config.get("model", {})
        sizes = (model.get("kernel_size"), model.get("stride"), model.get("readout_kernel"))
        named = {(10, 3, 5): "SNN (preset=people)", (30, 5, 12): "SNN (preset=paper)"}
        return named.get(sizes, f"SNN (kernel {sizes[0]}, stride {sizes[1]}, readout {sizes[2]})")
    from snn_cl.learn.contenders import contender_label

    train = config.get("train_data")
    where = "its own learning sequence" if not train else test_setting(train)
    return f"{contender_label(detector)}, offline on {where}"


def read_runs(folders) -> dict:
    """``{test setting: {contender: {seed: per-seed row}}}`` from every ``metrics.json`` under ``folders``."""
    table = defaultdict(lambda: defaultdict(dict))
    for folder in folders:
        for path in sorted(Path(folder).rglob("metrics.json")):
            metrics = json.loads(path.read_text())
            if "per_seed" not in metrics:
                continue
            setting, who = test_setting(metrics.get("config", {})), contender(metrics)
            key = contender_key(metrics)  # its scores' prefix: snn, cnn_dvs, cnn_dvs_finetuned, ...
            negatives = {r["seed"]: r for r in metrics.get("negatives", {}).get("per_seed", [])}
            for row in metrics["per_seed"]:
                neg = negatives.get(row["seed"])
                table[setting][who][row["seed"]] = {
                    "peak_f1": row[f"{key}_peak_f1"],
                    "references_peak_f1": row.get("references_peak_f1", {}),
                    "false_alarms": None if neg is None else neg.get(key, neg.get("snn")),
                    "references_false_alarms": None if neg is None else neg["references"],
                    "run": str(path),
                }
    return table


def summarize(table: dict) -> dict:
    from snn_cl.eval.stats import mean_interval, paired_difference, welch_difference

    out = {}
    for setting, contenders in table.items():
        rows, references = {}, defaultdict(list)
        for who, seeds in sorted(contenders.items()):
            order = sorted(seeds)
            f1 = [seeds[s]["peak_f1"] for s in order]
            row = {"seeds": order, "peak_f1": mean_interval(f1).as_dict(), "per_seed": dict(zip(order, f1))}
            fa = [seeds[s]["false_alarms"] for s in order if seeds[s]["false_alarms"] is not None]
            if fa:
                row["false_alarms_per_frame"] = mean_interval(fa).as_dict()
            rows[who] = row
            for s in order:
                for spec, value in seeds[s].get("references_peak_f1", {}).items():
                    references[spec].append(value)
                if seeds[s]["references_false_alarms"]:
                    for spec, value in seeds[s]["references_false_alarms"].items():
                        references[f"{spec} false alarms per frame"].append(value)
        differences = {}
        for snn in (w for w in rows if w.startswith("SNN")):
            for cnn in (w for w in rows if w.startswith("CNN-DVS")):
                a, b = rows[snn], rows[cnn]
                shared = sorted(set(a["seeds"]) & set(b["seeds"]))
                welch = welch_difference(list(a["per_seed"].values()), list(b["per_seed"].values())).as_dict()
                entry = {"welch": welch, "relative": welch["mean"] / b["peak_f1"]["mean"]}
                if len(shared) >= 2:
                    entry["paired"] = paired_difference(
                        [a["per_seed"][s] for s in shared], [b["per_seed"][s] for s in shared]
                    ).as_dict()
                differences[f"{snn} - {cnn}"] = entry
        out[setting] = {
            "contenders": rows,
            # no learning: the same test maps in every run, so one value (the mean guards rounding)
            "references": {spec: sum(v) / len(v) for spec, v in references.items()},
            "differences": differences,
        }
    return out


def lines(summary: dict) -> list[str]:
    from snn_cl.eval.stats import interval_text

    text = []
    for setting, entry in summary.items():
        text.append(f"== tested on {setting}")
        for who, row in entry["contenders"].items():
            fa = row.get("false_alarms_per_frame")
            fa_text = f"; false alarms per frame {interval_text(fa, 2)}" if fa else ""
            text.append(
                f"{who}: peak F1 {interval_text(row['peak_f1'])} (n = {len(row['seeds'])}, seeds {row['seeds']}){fa_text}"
            )
        refs = ", ".join(f"{k} {v:.3f}" for k, v in sorted(entry["references"].items()))
        text.append(f"references (no learning): {refs}")
        for name, d in entry["differences"].items():
            paired = f"; paired {interval_text(d['paired'])} (n = {d['paired']['n']})" if "paired" in d else ""
            text.append(
                f"{name}: Welch {interval_text(d['welch'])}{paired}; relative {100 * d['relative']:+.0f} % "
                f"(the paper: {100 * PAPER_CLAIM:+.0f} %)"
            )
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folders", nargs="+", type=Path)
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = ap.parse_args(argv)
    missing = [f for f in args.folders if not f.is_dir()]
    if missing:
        print(f"shift_figures: {missing[0]}: no such folder", file=sys.stderr)
        return 2
    summary = summarize(read_runs(args.folders))
    if not summary:
        print(f"shift_figures: no metrics.json under {', '.join(map(str, args.folders))}", file=sys.stderr)
        return 2
    for line in lines(summary):
        print(line)
    if args.json is not None:
        from snn_cl._atomic import write_json

        write_json(args.json, summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
