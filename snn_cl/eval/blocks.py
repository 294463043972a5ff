"""Seeds run in blocks: one sweep whose seeds were run on two machines or two code paths.

A learner's seed gives other spikes on another CPU or through another, rounding-different code path
(docs/model.md, "Performance": "Across CPUs"), and that change may shift the seed mean, not only
the single runs. A sweep whose seeds 0-4 ran on one machine and seeds 5-9 on another is then two
blocks, and a comparison that pairs a seed of one block with the same seed of the other mixes the
setting's effect with the machine's. These functions keep them apart:

* :func:`design_blocks` fixes, per seed, the block the sweep's configurations ran it in (the block
  most configurations hold it in; ties go to the later block), so every configuration's figure is
  made of the same blocks as far as its seeds allow;
* :func:`row_values` is a configuration's value per seed, from its seed's design block where it has
  it, else from the latest block it has;
* :func:`blocked_paired` pairs two configurations seed by seed inside one block (the design block
  when both have it there, else the latest block both have it in), never across blocks;
* :func:`block_effect` is what changing block does to the same configuration and seed: the paired
  difference ``later - earlier`` over every (configuration, seed) held in both.

The values are plain floats (a 3-fold peak F1, say); ``experiments/blocked_sweep.py`` reads them from
finished runs' ``metrics.json``.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

from snn_cl.eval.stats import SeedSummary, mean_interval

__all__ = ["Unit", "design_blocks", "row_values", "blocked_paired", "block_effect"]


@dataclass(frozen=True)
class Unit:
    """One seed of one configuration (``row``) run in one ``block``, with its ``value``."""

    row: str
    seed: int
    block: str
    value: float


def _index(units, blocks) -> dict[tuple[str, int, str], float]:
    out = {}
    for u in units:
        if u.block not in blocks:
            raise ValueError(f"unit {u}: block {u.block!r} is not one of the blocks {list(blocks)}")
        key = (u.row, u.seed, u.block)
        if key in out:
            raise ValueError(f"configuration {u.row!r}, seed {u.seed}, block {u.block!r}: held twice")
        out[key] = float(u.value)
    return out


def design_blocks(units, blocks) -> dict[int, str]:
    """Per seed, the block most configurations ran it in (``blocks`` in order, earlier first; a tie
    goes to the later block)."""
    blocks = list(blocks)
    index = _index(units, blocks)
    counts: dict[int, Counter] = {}
    for _row, seed, block in index:
        counts.setdefault(seed, Counter())[block] += 1
    return {seed: max(blocks, key=lambda b: (c[b], blocks.index(b))) for seed, c in sorted(counts.items())}


def row_values(units, blocks, row: str) -> dict[int, tuple[str, float]]:
    """``{seed: (block, value)}`` of configuration ``row``: its seed's design block where it ran the
    seed there, else the latest block it ran the seed in."""
    blocks = list(blocks)
    index = _index(units, blocks)
    design = design_blocks(units, blocks)
    out = {}
    for seed, chosen in design.items():
        held = [b for b in blocks if (row, seed, b) in index]
        if held:
            block = chosen if chosen in held else held[-1]
            out[seed] = (block, index[(row, seed, block)])
    return out


def blocked_paired(units, blocks, row: str, baseline: str) -> tuple[SeedSummary | None, list]:
    """``row - baseline`` paired by seed inside one block per seed: the seed's design block when both
    hold it there, else the latest block both hold it in; seeds the two never ran in a common block
    are left out.  Returns the summary (None when no seed pairs) and the pairs
    ``[(seed, block, difference)]``."""
    blocks = list(blocks)
    index = _index(units, blocks)
    design = design_blocks(units, blocks)
    pairs = []
    for seed, chosen in design.items():
        shared = [b for b in blocks if (row, seed, b) in index and (baseline, seed, b) in index]
        if shared:
            block = chosen if chosen in shared else shared[-1]
            pairs.append((seed, block, index[(row, seed, block)] - index[(baseline, seed, block)]))
    summary = mean_interval([d for _, _, d in pairs]) if pairs else None
    return summary, pairs


def block_effect(units, earlier: str, later: str) -> tuple[SeedSummary | None, list]:
    """``later - earlier`` over every (configuration, seed) held in both blocks: what the change of
    machine or code path does to the same run.  Returns the summary (None when nothing is held in
    both) and ``[(row, seed, difference)]``."""
    index = _index(units, {u.block for u in units} | {earlier, later})
    pairs = sorted(
        (row, seed, index[(row, seed, later)] - value)
        for (row, seed, block), value in index.items()
        if block == earlier and (row, seed, later) in index
    )
    summary = mean_interval([d for _, _, d in pairs]) if pairs else None
    return summary, pairs
