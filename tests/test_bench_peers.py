"""benchmarks/bench_peers.py without its peer: arguments checked before any work, one line when BindsNET
is missing, and our variants timed over the same blocks (no timing is asserted)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

from snn_cl.learn import LearnerConfig

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
bench_peers = pytest.importorskip("bench_peers")  # needs hydra (the app extra), as the benchmarks do


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--threads", "0"], "expected an integer >= 1, got '0'"),
        (["--threads", "auto"], "expected an integer >= 1, got 'auto'"),
        (["--steps", "10", "--block", "20"], "--steps 10 is less than one block (--block 20)"),
        (["--block", "0"], "--block: expected a positive integer, got 0"),
    ],
)
def test_bad_arguments_are_refused_in_one_line(argv, message, capsys):
    with pytest.raises(SystemExit):
        bench_peers.parse_args(argv)
    assert message in capsys.readouterr().err


def test_defaults_time_one_and_two_threads_with_bindsnet():
    args = bench_peers.parse_args([])
    assert args.threads == [1, 2] and args.preset == "people" and not args.no_bindsnet


def test_missing_bindsnet_is_said_in_one_line(monkeypatch):
    monkeypatch.setitem(sys.modules, "bindsnet", None)  # import bindsnet raises ImportError
    version, line = bench_peers.bindsnet_status()
    assert version is None
    assert line.startswith("BindsNET is not installed") and "peers-requirements.txt" in line and "\n" not in line


def test_without_bindsnet_ours_are_timed_over_the_same_blocks(threads):
    config = LearnerConfig(height=30, width=40, kernel_size=10, stride=5, n_kernels=4, readout_kernel=3)
    g = torch.Generator().manual_seed(0)
    steps = [(torch.rand(2, 30, 40, generator=g) < 0.05, None) for _ in range(12)]
    variants = bench_peers.build_variants(config, blas=True, bindsnet=False)
    res = bench_peers.measure(steps, variants, threads=1, warmup=2, block=5)
    assert list(res["variants"]) == ["learner", "blas", "inference"]
    assert res["steps"] == 10 and res["threads"] == 1 and torch.get_num_threads() == 1
    for r in res["variants"].values():
        assert len(r["blocks_s"]) == 2 and r["steps_per_s"] > 0 and "vs_bindsnet" not in r
