"""The C++ kernels as torch operators (schemas and fake implementations, checked by opcheck) and
``torch.compile`` of the inference network: one graph per step, no break, the eager maps."""

from __future__ import annotations

import pytest
import torch
import torch._dynamo

from snn_cl.learn import ContinualDetector
from snn_cl.nn import ConvDLBP, backend
from snn_cl.nn.custom_ops import OPERATORS, OPS

SMALL = dict(height=40, width=50, kernel_size=10, stride=5, n_kernels=8, readout_kernel=4, init_std=0.05)

needs_kernels = pytest.mark.skipif(not backend.available(), reason="the C++ kernels cannot be built here (no compiler)")


def _spikes(steps, streams=None, density=0.06, seed=0):
    g = torch.Generator().manual_seed(seed)
    lead = (steps,) if streams is None else (steps, streams)
    return torch.rand(*lead, 2, 40, 50, generator=g) < density


def _operator_inputs() -> dict:
    """Consistent inputs for each operator: a 20 x 24 frame, 10 x 10 patches at stride 5 (3 x 3 of
    them, N = 200), M = 8 kernels."""
    g = torch.Generator().manual_seed(0)
    r = lambda *shape: torch.randn(*shape, generator=g)
    signed = lambda *shape: (
        (torch.rand(*shape, generator=g) < 0.2).float() - (torch.rand(*shape, generator=g) < 0.2).float()
    )
    R, M, N = 9, 8, 200
    spikes = torch.rand(1, 2, 20, 24, generator=g) < 0.1
    flat, _, _, row_start = backend.load().active_pairs(spikes, 10, 5, 3, 3)
    c = signed(R, M)
    return {
        "lif_pp_fused_": (r(R, M), 0.1 * r(R, M), 0.1 * r(R, M), torch.zeros(R, M), 0.07, 0.15),
        "trace_step_": (
            (torch.rand(R, M, generator=g) < 0.2).float(),
            r(R, M),
            r(R, M),
            torch.zeros(R, M),
            0.78,
            0.54,
            1.0,
            0.8,
        ),
        "active_pairs": (spikes, 10, 5, 3, 3),
        "welford_var": ((torch.rand(R, 50, generator=g, dtype=torch.float64) < 0.3).double() * r(R, 50).double(),),
        "spikes_by_column": (c, int(torch.count_nonzero(c))),
        "error_layer_sparse_": (
            r(R, N),
            r(R, N),
            r(R, N),
            torch.zeros(R, N),
            c,
            r(M, N),
            flat,
            row_start,
            0.6,
            0.3,
            78.0,
            0.07,
            0.15,
        ),
        "trace_stdp_sparse_": (c, signed(R, N), r(R, M), r(R, N), 1.0, 0.5, 0.54),
        "td_sparse_update": (flat, r(R, M), c, r(1, 2, 20, 24), 3, 10, 5),
        "readout_forward": (r(2, 8, 10, 12), r(1, 8, 4, 4), r(1)),
        "readout_backward": (r(2, 1, 7, 9), r(2, 8, 10, 12), r(1, 8, 4, 4), True, True),
    }


@needs_kernels
@pytest.mark.parametrize("name", OPERATORS)
def test_each_operator_passes_opcheck_against_its_schema_and_fake(name):
    # the schema's mutations, the fake's shapes and dtypes, and the graph AOTAutograd traces with it
    torch.library.opcheck(getattr(OPS, name).default, _operator_inputs()[name])


@needs_kernels
def test_the_operators_compute_what_the_extension_functions_compute():
    module = backend.load()
    for name, args in _operator_inputs().items():
        if name == "lif_pp_fused_":  # the function also takes count_spikes and returns the count
            by_op, by_fn = (
                [a.clone() if torch.is_tensor(a) else a for a in args],
                [a.clone() if torch.is_tensor(a) else a for a in args],
            )
            OPS.lif_pp_fused_(*by_op)
            assert module.lif_pp_fused_(*by_fn, True) >= 0
        else:
            by_op = [a.clone() if torch.is_tensor(a) else a for a in args]
            by_fn = [a.clone() if torch.is_tensor(a) else a for a in args]
            out_op, out_fn = getattr(OPS, name)(*by_op), getattr(module, name)(*by_fn)
            outs_op = [] if out_op is None else list(out_op) if isinstance(out_op, (list, tuple)) else [out_op]
            outs_fn = [] if out_fn is None else list(out_fn) if isinstance(out_fn, (list, tuple)) else [out_fn]
            for a, b in zip(outs_op, outs_fn):
                assert torch.equal(a, b), name
        for a, b in zip(by_op, by_fn):  # the mutated arguments too
            if torch.is_tensor(a):
                assert torch.equal(a, b), name
    grads = OPS.readout_backward(*_operator_inputs()["readout_backward"][:3], True, False)
    assert grads[1].numel() == 0  # not asked for: empty


def _breaks(fn, *args):
    torch._dynamo.reset()
    explained = torch._dynamo.explain(fn)(*args)
    return explained.graph_count, [str(b.reason).splitlines()[0] for b in explained.break_reasons]


@needs_kernels
@torch._dynamo.config.patch(capture_dynamic_output_shape_ops=True)
def test_the_inference_step_traces_into_one_graph_without_a_break():
    x = _spikes(3)
    det = ContinualDetector(**SMALL).export_inference()
    det.step(x[0])
    assert _breaks(det.snn, x[1][None]) == (1, [])
    assert _breaks(det.step, x[2]) == (1, [])
    batch = ContinualDetector(**SMALL).export_inference(streams=3)
    assert _breaks(batch.step, _spikes(1, streams=3)[0]) == (1, [])
    # on the eager kernels (float64 here; on a GPU) the active pairs come from torch's own ops
    with backend.use("eager"):
        double = ContinualDetector(**SMALL).export_inference().double()
        assert _breaks(double.step, x[2]) == (1, [])
    # the coding and error layers of a learner too, on the exact and on the spike-driven kernels
    for sparse in (False, True):
        net = ConvDLBP(40, 50, 2, 10, 5, 8, init_std=0.05, sparse_kernels=sparse)
        assert _breaks(net, x[1][None]) == (1, []), sparse
    torch._dynamo.reset()


@needs_kernels
@torch._dynamo.config.patch(capture_dynamic_output_shape_ops=False)
def test_without_the_dynamic_shape_flag_the_only_break_is_the_count_of_active_inputs():
    det = ContinualDetector(**SMALL).export_inference()
    _, reasons = _breaks(det.snn, _spikes(1)[0][None])
    assert reasons and all("Dynamic shape operator" in r for r in reasons)
    torch._dynamo.reset()


@needs_kernels
def test_a_compiled_step_gives_the_eager_maps_and_state(one_thread):
    # 70 steps: past a flush of tiny values (every 64 steps) and three laps of the rate window
    x = _spikes(70, streams=2, seed=1)
    learner = ContinualDetector(**SMALL)
    learner(_spikes(30, seed=2), {0: torch.ones(learner.grid)})
    eager, compiled = learner.export_inference(streams=2), learner.export_inference(streams=2)
    compiled.compile_step(backend="aot_eager")  # the graph run by torch's own kernels: the same bits
    assert torch.equal(compiled(x), eager(x))
    for key, value in eager.state_dict().items():
        assert torch.equal(value, compiled.state_dict()[key]), key
    del compiled.step  # back to the eager step
    assert torch.equal(compiled(x[:5]), eager(x[:5]))
    torch._dynamo.reset()


@pytest.mark.slow
@needs_kernels
def test_an_inductor_compiled_step_agrees_with_eager_to_rounding(one_thread):
    x = _spikes(70, seed=3)
    eager, compiled = ContinualDetector(**SMALL).export_inference(), ContinualDetector(**SMALL).export_inference()
    compiled.compile_step()  # inductor: fused elementwise code, another rounding
    torch.testing.assert_close(compiled(x), eager(x), rtol=0, atol=1e-4)
    torch._dynamo.reset()
