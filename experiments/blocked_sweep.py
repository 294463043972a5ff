"""A sweep whose seeds ran in blocks (two machines, two code paths): each configuration's seed mean
and its paired differences, pairing a seed only inside one block (:mod:`snn_cl.eval.blocks`).

    python experiments/blocked_sweep.py \\
        --block 2026-12-17=results/2026-12-17-snn-sweeps --block 2026-12-25=results/2026-12-25-sweep-seeds \\
        --rows learner.gamma learner.lambda_u learner.lambda_s learner.unsupervised \\
        --between model.sparse_kernels \\
        --baseline "learner.gamma=0.5 learner.lambda_u=0.0 learner.lambda_s=1.0 learner.unsupervised=negative" \\
        --json results/2026-12-25-sweep-seeds/blocked.json --md results/2026-12-25-sweep-seeds/blocked.md

Blocks are given earlier first, each a name and a folder of finished runs (sub-folders with a
``metrics.json``, as ``experiments/gather_results.py`` copies them).  A configuration is the runs'
values of the ``--rows`` settings (read from the stored config, :func:`snn_cl.config.result_configuration`);
every other setting must be the same for every run of a block, and the blocks may differ only in the
settings ``--between`` names (a code path that computes the same model, say): anything else is
refused with the setting named.  Printed, and written to ``--json``: per configuration the seed mean
[95 % interval] over its seeds (each from its design block), per block the same, each ``--baseline``'s
paired difference (pairs inside a block only) with the per-block ones, and the block effect (the
later block minus the earlier on the same configuration and seed); ``--md`` writes the rows as one
Markdown table.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _seed_text(seeds) -> str:
    seeds, parts, start = sorted(seeds), [], None
    for i, s in enumerate(seeds):
        if start is None:
            start = s
        if i + 1 == len(seeds) or seeds[i + 1] != s + 1:
            parts.append(f"{start}" if start == s else f"{start}-{s}")
            start = None
    return ",".join(parts) or "none"


def read_blocks(blocks: list[tuple[str, Path]], rows: list[str], between: set[str]):
    """The units (one per configuration, seed and block: the 3-fold peak F1), the references' per
    seed values, and per block its common settings and the platforms its runs recorded."""
    from snn_cl.config import result_configuration
    from snn_cl.eval.blocks import Unit
    from snn_cl.eval.registry import contender_key

    units, references, common, platforms = [], {}, {}, {}
    for name, folder in blocks:
        files = sorted(Path(folder).glob("*/metrics.json"))
        if not files:
            raise ValueError(f"block {name}: {folder} holds no run folder with a metrics.json")
        for file in files:
            metrics = json.loads(file.read_text())
            config = result_configuration(metrics, file.parent)
            missing = [k for k in rows if k not in config]
            if missing:
                raise ValueError(f"{file}: no stored setting {missing[0]!r} (a --rows key)")
            row = " ".join(f"{k}={config[k]}" for k in rows)
            rest = {k: v for k, v in config.items() if k not in rows}
            if name not in common:
                common[name] = (rest, file)
            elif rest != common[name][0]:
                first, where = common[name]
                key = next(k for k in sorted(set(rest) | set(first)) if rest.get(k) != first.get(k))
                raise ValueError(
                    f"block {name}: {file.parent.name} and {where.parent.name} differ in {key} "
                    f"({rest.get(key)} | {first.get(key)}), which is not a --rows setting"
                )
            platform = metrics.get("platform") or {}
            platforms.setdefault(name, set()).add(
                f"{platform['cpu']}, torch CPU capability {platform['cpu_capability']}" if platform else "not recorded"
            )
            key = contender_key(metrics)
            for seed_row in metrics["per_seed"]:
                seed = int(seed_row["seed"])
                units.append(Unit(row, seed, name, float(seed_row[f"{key}_peak_f1"])))
                for ref in ("density", "reference"):
                    if f"{ref}_peak_f1" in seed_row:
                        references.setdefault((ref, name), {})[seed] = float(seed_row[f"{ref}_peak_f1"])
    names = [n for n, _ in blocks]
    for a, b in zip(names, names[1:]):
        ra, rb = common[a][0], common[b][0]
        differing = sorted(k for k in set(ra) | set(rb) if ra.get(k) != rb.get(k))
        unnamed = [k for k in differing if k not in between]
        if unnamed:
            k = unnamed[0]
            raise ValueError(
                f"blocks {a} and {b} differ in {k} ({ra.get(k, 'absent')} | {rb.get(k, 'absent')}), "
                "which --between does not name"
            )
    return units, references, {n: common[n][0] for n in names}, platforms


def analyse(blocks, rows, between, baselines) -> dict:
    from snn_cl.eval.blocks import block_effect, blocked_paired, design_blocks, row_values
    from snn_cl.eval.stats import mean_interval

    units, references, common, platforms = read_blocks(blocks, rows, set(between))
    names = [n for n, _ in blocks]
    configurations = sorted({u.row for u in units})
    for baseline in baselines:
        if baseline not in configurations:
            raise ValueError(f"--baseline {baseline!r}: no such configuration; they are: {configurations}")
    design = design_blocks(units, names)
    out = {
        "blocks": {
            n: {
                "folder": str(f),
                "platforms": sorted(platforms[n]),
                "between": {k: common[n].get(k) for k in between},
            }
            for n, f in blocks
        },
        "design": {str(s): b for s, b in design.items()},
        "rows": {},
        "block_effect": {},
        "references": {},
    }
    for (ref, block), per_seed in sorted(references.items()):
        out["references"][f"{ref} @ {block}"] = mean_interval(list(per_seed.values())).as_dict()
    for row in configurations:
        values = row_values(units, names, row)
        entry = {
            "seeds": {str(s): {"block": b, "value": v} for s, (b, v) in values.items()},
            "mean": mean_interval([v for _, v in values.values()]).as_dict(),
            "by_block": {},
            "minus": {},
        }
        for block in names:
            own = [u.value for u in units if u.row == row and u.block == block]
            if own:
                entry["by_block"][block] = mean_interval(own).as_dict() | {
                    "seeds": _seed_text(u.seed for u in units if u.row == row and u.block == block)
                }
        for baseline in baselines:
            if baseline == row:
                continue
            summary, pairs = blocked_paired(units, names, row, baseline)
            if summary is None:
                continue
            per_block = {}
            for block in names:
                inside = [d for _, b, d in pairs if b == block]
                if inside:
                    per_block[block] = mean_interval(inside).as_dict()
            entry["minus"][baseline] = summary.as_dict() | {
                "pairs": [[s, b, d] for s, b, d in pairs],
                "by_block": per_block,
            }
        out["rows"][row] = entry
    for a, b in zip(names, names[1:]):
        summary, pairs = block_effect(units, a, b)
        if summary is not None:
            out["block_effect"][f"{b} - {a}"] = summary.as_dict() | {"pairs": [[r, s, d] for r, s, d in pairs]}
    return out


def report(result: dict) -> list[str]:
    from snn_cl.eval.stats import interval_text

    lines = []
    for name, block in result["blocks"].items():
        settings = " ".join(f"{k}={v}" for k, v in block["between"].items())
        lines.append(f"block {name}: {block['folder']} ({'; '.join(block['platforms'])}) {settings}".rstrip())
    by_block: dict[str, list[int]] = {}
    for seed, block in result["design"].items():
        by_block.setdefault(block, []).append(int(seed))
    lines.append("design: " + "; ".join(f"seeds {_seed_text(s)} @ {b}" for b, s in by_block.items()))
    for name, summary in result["references"].items():
        lines.append(f"reference {name}: {interval_text(summary)}")
    for row, entry in result["rows"].items():
        composition = {}
        for seed, cell in entry["seeds"].items():
            composition.setdefault(cell["block"], []).append(int(seed))
        made = ", ".join(f"{_seed_text(s)} @ {b}" for b, s in composition.items())
        lines.append(f"{row}: {interval_text(entry['mean'])} (n = {entry['mean']['n']}: {made})")
        for block, summary in entry["by_block"].items():
            lines.append(f"    @ {block}: {interval_text(summary)} (seeds {summary['seeds']})")
        for baseline, summary in entry["minus"].items():
            inside = ", ".join(f"@ {b} {interval_text(s, 3)} (n = {s['n']})" for b, s in summary["by_block"].items())
            lines.append(
                f"    minus {baseline}: {interval_text(summary, 3)} (n = {summary['n']}, paired inside blocks; {inside})"
            )
    for name, effect in result["block_effect"].items():
        lines.append(f"block effect {name} (same configuration and seed): {interval_text(effect)} (n = {effect['n']})")
    return lines


def markdown(result: dict) -> list[str]:
    """The rows as one Markdown table: configuration, its seeds by block, the seed mean, each block's
    mean, and each baseline's paired difference (with the per-block ones)."""
    from snn_cl.eval.stats import interval_text

    names = list(result["blocks"])
    baselines = list(dict.fromkeys(b for e in result["rows"].values() for b in e["minus"]))
    head = ["configuration", "seeds", "peak F1", *(f"@ {n}" for n in names), *(f"minus {b}" for b in baselines)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row, entry in result["rows"].items():
        composition = {}
        for seed, cell in entry["seeds"].items():
            composition.setdefault(cell["block"], []).append(int(seed))
        cells = [
            row,
            "; ".join(f"{_seed_text(s)} @ {b}" for b, s in composition.items()),
            f"{interval_text(entry['mean'])} (n = {entry['mean']['n']})",
        ]
        for n in names:
            summary = entry["by_block"].get(n)
            cells.append(f"{interval_text(summary)} ({summary['seeds']})" if summary else "")
        for b in baselines:
            d = entry["minus"].get(b)
            if d is None:
                cells.append("")
                continue
            inside = "; ".join(f"@ {k} {interval_text(v)} (n = {v['n']})" for k, v in d["by_block"].items())
            cells.append(f"**{interval_text(d)}** (n = {d['n']}; {inside})")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--block", action="append", required=True, metavar="NAME=FOLDER", help="earlier first")
    ap.add_argument("--rows", nargs="+", required=True, metavar="KEY", help="the settings that make a configuration")
    ap.add_argument("--between", nargs="*", default=[], metavar="KEY", help="settings the blocks may differ in")
    ap.add_argument("--baseline", action="append", default=[], help="a configuration as printed, e.g. 'k=v k2=v2'")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--md", type=Path, default=None, help="the rows as a Markdown table")
    args = ap.parse_args(argv)
    blocks = []
    for spec in args.block:
        name, sep, folder = spec.partition("=")
        if not sep or not name or not folder:
            print(f"error: --block {spec!r}: expected NAME=FOLDER", file=sys.stderr)
            return 2
        if not Path(folder).is_dir():
            print(f"error: --block {spec!r}: {folder} is not a folder", file=sys.stderr)
            return 2
        blocks.append((name, Path(folder)))
    if len({n for n, _ in blocks}) < len(blocks):
        print("error: --block: two blocks have the same name", file=sys.stderr)
        return 2
    try:
        result = analyse(blocks, args.rows, args.between, args.baseline)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print("\n".join(report(result)))
    if args.json is not None:
        from snn_cl._atomic import write_json

        print(f"written: {write_json(args.json, result)}")
    if args.md is not None:
        from snn_cl._atomic import atomic_path

        with atomic_path(args.md, ".tmp.md") as tmp:
            tmp.write_text("\n".join(markdown(result)) + "\n")
        print(f"written: {args.md}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
