"""experiments/spike_driven_rounding.py: one learner step of each float32 path against the float64 step."""

from __future__ import annotations

import torch

from experiments import spike_driven_rounding as script
from snn_cl.learn import ContinualDetector, LearnerConfig
from snn_cl.nn import backend

SMALL = dict(height=40, width=50, kernel_size=10, stride=5, n_kernels=8, readout_kernel=4, init_std=0.05)


def test_both_float32_steps_land_within_rounding_of_the_float64_step(one_thread):
    config = LearnerConfig(**SMALL)
    g = torch.Generator().manual_seed(3)
    steps = torch.rand(40, 1, 2, 40, 50, generator=g) < 0.08
    label = torch.zeros(7, 9)
    label[2:5, 3:6] = 1.0
    det = ContinualDetector(config)
    for k in range(30):
        det.step(steps[k], label if k == 0 else None)
    state = det.checkpoint_state()
    exact = script.one_step(config, state, steps[30], None, "exact64")
    variants = ("default", "spike_driven") if backend.available() else ("default",)
    for variant in variants:
        rows = script.compare(script.one_step(config, state, steps[30], None, variant), exact)
        assert rows["coding_spikes"]["spikes"] > 0 and rows["error_spikes"]["spikes"] > 0
        assert all(rows[name]["flips"] == 0 for name in script.SPIKES), variant
        # a float32 rounding of the step: a few units of eps32 at each tensor's scale, not a different step
        worst = max(row["max"] for name, row in rows.items() if name not in script.SPIKES)
        assert worst < 64, (variant, worst)
    # the source detector's state is untouched by the three steps taken from it
    again = script.one_step(config, state, steps[30], None, "default")
    first = script.one_step(config, det.checkpoint_state(), steps[30], None, "default")
    for name in again:
        assert (again[name] == first[name]).all(), name
