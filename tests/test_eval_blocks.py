"""Seeds run in blocks (two machines / code paths): pairs stay inside a block, the block's own shift
is measured, and the sweep script refuses blocks that differ in a setting nobody declared."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from snn_cl.eval.blocks import Unit, block_effect, blocked_paired, design_blocks, row_values

SHIFT = 0.1  # what block "b" does to every run
GAIN = 0.05  # what the configuration "x" does over the baseline, in either block


def _units():
    """Seeds 0-4 of every configuration in block a, 5-9 in block b; the baseline also ran 5-9 in
    a, and seed 3 of x ran only in b (the baseline's seed 3 only in a)."""
    rng = np.random.default_rng(0)
    seed_luck = rng.normal(0.0, 0.05, size=10)
    units = []
    for seed in range(10):
        base = 0.4 + seed_luck[seed]
        blocks = ["a"] if seed < 5 else ["a", "b"]
        for block in blocks:
            units.append(Unit("base", seed, block, base + (SHIFT if block == "b" else 0.0)))
        x_blocks = ["b"] if seed == 3 else (["a"] if seed < 5 else ["b"])
        for block in x_blocks:
            units.append(Unit("x", seed, block, base + GAIN + (SHIFT if block == "b" else 0.0)))
        units.append(Unit("y", seed, "a" if seed < 5 else "b", base))
    return units


def test_design_and_row_values_follow_the_block_most_configurations_ran_a_seed_in():
    units = _units()
    design = design_blocks(units, ["a", "b"])
    assert design == {s: ("a" if s < 5 else "b") for s in range(10)}
    base = row_values(units, ["a", "b"], "base")
    assert {s: b for s, (b, _) in base.items()} == design  # its seeds 5-9 from b, though it has them in a
    x = row_values(units, ["a", "b"], "x")
    assert x[3][0] == "b"  # not in its design block: the block it has


def test_pairs_never_cross_blocks_and_recover_the_setting_effect():
    units = _units()
    summary, pairs = blocked_paired(units, ["a", "b"], "x", "base")
    # seed 3: x only in b, the baseline only in a -> no pair; every other seed pairs inside one block
    assert [s for s, _, _ in pairs] == [0, 1, 2, 4, 5, 6, 7, 8, 9]
    assert all(b == ("a" if s < 5 else "b") for s, b, _ in pairs)
    np.testing.assert_allclose([d for _, _, d in pairs], GAIN, atol=1e-12)
    assert summary.n == 9 and summary.mean == pytest.approx(GAIN)


def test_block_effect_is_the_same_run_moved_to_the_other_block():
    summary, pairs = block_effect(_units(), "a", "b")
    assert [(r, s) for r, s, _ in pairs] == [("base", s) for s in range(5, 10)]  # y never ran twice
    assert summary.mean == pytest.approx(SHIFT) and summary.n == 5


def test_a_unit_held_twice_or_in_an_unknown_block_is_refused():
    twice = [Unit("x", 0, "a", 0.1), Unit("x", 0, "a", 0.2)]
    with pytest.raises(ValueError, match="seed 0, block 'a': held twice"):
        design_blocks(twice, ["a"])
    with pytest.raises(ValueError, match="block 'c' is not one of the blocks"):
        row_values([Unit("x", 0, "c", 0.1)], ["a", "b"], "x")


def _script():
    path = Path(__file__).parents[1] / "experiments" / "blocked_sweep.py"
    spec = importlib.util.spec_from_file_location("blocked_sweep", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _run(folder: Path, name: str, seed: int, gamma: float, value: float, sparse: bool, stride: int = 5):
    run = folder / name
    run.mkdir(parents=True)
    metrics = {
        "detector": "snn",
        "config": {"learner": {"gamma": gamma}, "model": {"sparse_kernels": sparse, "stride": stride}},
        "per_seed": [{"seed": seed, "snn_peak_f1": value, "density_peak_f1": 0.5}],
        "runs": [],
        "folds": [[0, 1]],
        "platform": {"cpu": "test CPU", "cpu_capability": "AVX2" if not sparse else "AVX512"},
    }
    (run / "metrics.json").write_text(json.dumps(metrics))


def test_the_script_pairs_inside_blocks_and_refuses_an_undeclared_difference(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    for seed in range(3):
        _run(a, f"g05-{seed}", seed, 0.5, 0.40 + 0.01 * seed, sparse=False)
        _run(a, f"g2-{seed}", seed, 2.0, 0.45 + 0.01 * seed, sparse=False)
    for seed in range(3, 6):
        _run(b, f"g05-{seed}", seed, 0.5, 0.30 + 0.01 * seed, sparse=True)
        _run(b, f"g2-{seed}", seed, 2.0, 0.35 + 0.01 * seed, sparse=True)
    script = _script()
    argv = ["--block", f"old={a}", "--block", f"new={b}", "--rows", "learner.gamma"]
    base = "learner.gamma=0.5"
    assert script.main([*argv, "--baseline", base]) == 2
    assert "differ in model.sparse_kernels (False | True), which --between does not name" in capsys.readouterr().err
    out = tmp_path / "blocked.json"
    table = tmp_path / "blocked.md"
    assert (
        script.main(
            [*argv, "--between", "model.sparse_kernels", "--baseline", base, "--json", str(out), "--md", str(table)]
        )
        == 0
    )
    assert "| learner.gamma=2.0 | 0-2 @ old; 3-5 @ new |" in table.read_text()
    printed = capsys.readouterr().out
    assert "test CPU, torch CPU capability AVX2" in printed
    result = json.loads(out.read_text())
    gain = result["rows"]["learner.gamma=2.0"]["minus"][base]
    assert gain["n"] == 6 and gain["mean"] == pytest.approx(0.05)
    assert gain["by_block"]["old"]["n"] == 3 and gain["by_block"]["new"]["n"] == 3
    # a setting that differs inside a block is not a block: refused, named
    _run(b, "g05-stride3", 9, 0.5, 0.3, sparse=True, stride=3)
    assert script.main([*argv, "--between", "model.sparse_kernels"]) == 2
    assert "differ in model.stride" in capsys.readouterr().err
