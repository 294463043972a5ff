"""How many oracle boxes set no cell of the label map?  Per sequence and label rule.

The scorer counts every person in the image; a box that sets no cell is a person the learner is
never shown (docs/lab/decisions.md, "Labels for every person").  For each sequence of a data config, the
oracle boxes of every frame (cached by the labelling) are mapped to the network input and counted
under each rule and geometry.

    python experiments/label_coverage.py                       # the reported vtest-drone sequences
    python experiments/label_coverage.py --data vtest_drone_tune [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys


def coverage(data: str = "vtest_drone") -> list[dict]:
    from hydra import compose, initialize_config_dir

    from snn_cl.app import CONFIG_DIR, sequence_loaders
    from snn_cl.labels.maps import GEOMETRIES, LABEL_RULES, boxes_without_cells
    from snn_cl.learn.loop import InputSettings, prepare_input

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=[f"data={data}", "progress=false"])
    rows = []
    for key, load in sequence_loaders(cfg).items():
        seq = load()
        inp = prepare_input(seq, InputSettings(downsample=int(cfg.data.downsample), dt_us=int(cfg.data.dt_us)))
        n_boxes = sum(len(b) for b in inp.boxes)
        row = {"sequence": seq.name, "frames": len(inp.boxes), "boxes": n_boxes}
        for geometry in GEOMETRIES:
            for rule in LABEL_RULES:
                missed = sum(
                    int(
                        boxes_without_cells(
                            b, inp.input_size, int(cfg.model.kernel_size), int(cfg.model.stride), geometry, rule=rule
                        ).sum()
                    )
                    for b in inp.boxes
                )
                row[f"{geometry}/{rule}"] = {"without_cell": missed, "fraction": missed / max(n_boxes, 1)}
        rows.append(row)
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", default="vtest_drone", help="a data config (default vtest_drone)")
    parser.add_argument("--json", default=None, help="also write the table here")
    args = parser.parse_args(argv)
    rows = coverage(args.data)
    keys = [k for k in rows[0] if "/" in k]
    print("| sequence | boxes | " + " | ".join(keys) + " |")
    print("|---|---|" + "---|" * len(keys))
    for row in rows:
        cells = [f"{row[k]['without_cell']} ({100 * row[k]['fraction']:.1f} %)" for k in keys]
        print(f"| {row['sequence']} | {row['boxes']} | " + " | ".join(cells) + " |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
