"""Speed paths (issue 10): the fused default is the eager reference bit for bit, the thread count
changes no result, the thread policy's choices, and the opt-in spike-driven kernels against
float64 references of the sums they replace."""

from __future__ import annotations

import pytest
import torch

from snn_cl import runtime
from snn_cl.learn import ContinualDetector
from snn_cl.nn import ConvDLBP, STDPParameters, TDFeedbackSynapse, backend
from snn_cl.nn.readout import AttentionReadout

# 40 x 50 input, 10 x 10 kernels at stride 5 -> 7 x 9 cells, 8 kernels, 4 x 4 readout
SMALL = dict(height=40, width=50, kernel_size=10, stride=5, n_kernels=8, readout_kernel=4, init_std=0.05)

needs_kernels = pytest.mark.skipif(not backend.available(), reason="the C++ kernels cannot be built here (no compiler)")


def _frames(steps, shape, density, seed):
    g = torch.Generator().manual_seed(seed)
    return [torch.rand(*shape, generator=g) < density for _ in range(steps)]


def _label(grid):
    y = torch.zeros(grid)
    y[2:5, 3:6] = 1.0
    return y


def _learn(det, frames, label_every=10):
    """Run the learner; collect every step's coding spikes, error spikes and TD spikes."""
    trace = []
    for k, s in enumerate(frames):
        det.step(s, _label(det.grid) if k % label_every == 0 else None)
        trace.append((det.snn.coding_spikes.clone(), det.snn.error_spikes.clone(), det.td.td_spikes.clone()))
    return trace


def _assert_same_run(a, b, trace_a, trace_b):
    for k, (x, y) in enumerate(zip(trace_a, trace_b)):
        for name, p, q in zip(("coding", "error", "td"), x, y):
            assert torch.equal(p, q), f"{name} spikes differ at step {k}"
    for key, value in a.state_dict().items():
        assert torch.equal(value, b.state_dict()[key]), key


@needs_kernels
def test_learner_default_is_fused_and_bit_identical_to_eager(one_thread):
    frames = _frames(60, (2, 40, 50), 0.08, 0)
    fused, eager = ContinualDetector(**SMALL), ContinualDetector(**SMALL, fused=False)
    assert fused.snn.fused and not eager.snn.fused
    a, b = _learn(fused, frames), _learn(eager, frames)
    assert sum(float(e.abs().sum()) for _, e, _ in a) > 0 and sum(float(u.abs().sum()) for _, _, u in a) > 0
    _assert_same_run(fused, eager, a, b)


@needs_kernels
@pytest.mark.slow
def test_paper_size_learner_fused_equals_eager_on_vtest_drone_input(threads):
    from snn_cl.data import load_unlabelled_vtest_drone
    from snn_cl.events import bin_events, downsample_events

    try:
        seq = load_unlabelled_vtest_drone(0, progress=False)
    except Exception as exc:  # pragma: no cover - the sequence cannot be built without vtest.avi
        pytest.skip(f"vtest-drone unavailable: {exc}")
    events, sensor = downsample_events(seq.events, seq.sensor_size, 2)
    t0 = int(events["t"][0]) + 100 * 5000
    frames = list(bin_events(events, sensor, 5000, t_start=t0, n_steps=30))  # steps 100-129, ~1.5 % of bins set
    runs = {}
    for name, fused, n_threads in (("fused", True, 1), ("eager", False, 1), ("fused, 2 threads", True, 2)):
        runtime.set_threads(n_threads)
        det = ContinualDetector(fused=fused)
        runs[name] = (det, _learn(det, frames))
    assert sum(float(c.abs().sum()) for c, _, _ in runs["fused"][1]) > 0
    _assert_same_run(*runs["fused"][:1], *runs["eager"][:1], runs["fused"][1], runs["eager"][1])
    _assert_same_run(*runs["fused"][:1], *runs["fused, 2 threads"][:1], runs["fused"][1], runs["fused, 2 threads"][1])


def test_learner_results_do_not_depend_on_the_thread_count(threads):
    # the thread policy may change torch's threads during a run: that must not change a bit
    frames = _frames(40, (2, 40, 50), 0.08, 1)
    runs = []
    for n_threads in (1, 2):
        runtime.set_threads(n_threads)
        det = ContinualDetector(**SMALL)
        runs.append((det, _learn(det, frames)))
    _assert_same_run(runs[0][0], runs[1][0], runs[0][1], runs[1][1])


# ------------------------------------------------------------------ thread policy
def test_policy_uses_the_cores_the_others_leave():
    policy = runtime.ThreadPolicy(max_threads=2)
    assert policy.choose(0.0, 2) == 2
    assert policy.choose(0.2, 2) == 2  # a little background load keeps both cores
    assert policy.choose(0.3, 2) == 1  # most of a core in use elsewhere: one thread
    assert policy.choose(1.0, 2) == 1
    assert policy.choose(5.0, 2) == 1  # never below one
    assert runtime.ThreadPolicy(max_threads=8).choose(2.0, 8) == 6


def test_policy_goes_down_at_once_and_up_after_two_windows(monkeypatch, threads):
    torch.set_num_threads(2)
    policy = runtime.ThreadPolicy(max_threads=2, interval_s=1e-9)
    readings = iter([(0.0, 2), (0.0, 2), (1.0, 2), (1.0, 2), (1.0, 2)])  # machine busy seconds, CPUs
    clock = iter([0.0, 0.0, 1.0, 2.0, 3.0])
    own = iter([0.0, 0.0, 0.0, 1.0, 2.0])
    monkeypatch.setattr(runtime, "machine_busy_seconds", lambda: next(readings))
    monkeypatch.setattr(runtime.time, "perf_counter", lambda: next(clock))
    monkeypatch.setattr(runtime.time, "process_time", lambda: next(own))
    monkeypatch.setattr(runtime, "others_cpu_cores", lambda window: 0.0)
    assert policy.tick() == 2  # first call: a short window found the machine quiet
    assert policy.tick() == 1 and policy.others == pytest.approx(1.0)  # another process used a core
    assert torch.get_num_threads() == 1
    assert policy.tick() == 1  # quiet again (all busy time was ours): one vote up
    assert policy.tick() == 2  # second window agrees: back to two
    assert torch.get_num_threads() == 2


def test_explicit_thread_settings_turn_the_policy_off(monkeypatch, threads):
    monkeypatch.setattr(runtime, "_enabled", None)
    monkeypatch.setenv("SNN_CL_THREADS", "1")
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    assert runtime.adapt_threads() == 1 and not runtime.thread_policy_active()
    runtime.use_thread_policy()
    assert runtime.thread_policy_active()
    torch.set_num_threads(3 - torch.get_num_threads())  # the user changes it during the run
    runtime.adapt_threads()
    assert not runtime.thread_policy_active()
    runtime.set_threads(1)
    assert torch.get_num_threads() == 1 and not runtime.thread_policy_active()


def test_bad_thread_settings_are_refused(monkeypatch):
    monkeypatch.setattr(runtime, "_enabled", None)
    monkeypatch.setenv("SNN_CL_THREADS", "many")
    with pytest.raises(ValueError, match="SNN_CL_THREADS: expected 'auto' or an integer >= 1, got 'many'"):
        runtime.adapt_threads()
    with pytest.raises(ValueError, match="set_threads: expected an integer >= 1"):
        runtime.set_threads(0)
    with pytest.raises(ValueError, match="max_threads"):
        runtime.ThreadPolicy(max_threads=0)


# ------------------------------------------------------------------ opt-in spike-driven kernels
def _close(fast, reference, what):
    scale = float(reference.abs().max())
    assert scale > 0, what
    err = float((fast.double() - reference.double()).abs().max())
    assert err <= 1e-5 * scale, f"{what}: max error {err:.3g} against a largest entry of {scale:.3g}"


@needs_kernels
def test_welford_kernel_is_torch_var_bit_for_bit(threads):
    # the scaler's per-step variance: rows of mostly zeros (silent cells), constant rows, odd sizes
    g = torch.Generator().manual_seed(11)
    kernels = backend.load()
    for C, n in ((64, 2255), (65, 609), (7, 1), (9, 17), (16, 3000)):
        x = torch.rand(C, n, generator=g, dtype=torch.float64) * (torch.rand(C, n, generator=g) < 0.1)
        x[0] = 0.25  # a constant row
        expected = x.var(dim=1, correction=0)
        for n_threads in (1, 2):
            torch.set_num_threads(n_threads)
            assert torch.equal(kernels.welford_var(x), expected), (C, n, n_threads)
    with pytest.raises(RuntimeError, match="float64"):
        kernels.welford_var(torch.zeros(3, 4))


@needs_kernels
def test_fused_scaler_gives_the_statistics_and_output_of_torch_var(one_thread):
    from snn_cl.nn.readout import OnlineStandardScaler

    g = torch.Generator().manual_seed(12)
    for momentum, streams in ((None, None), (0.01, None), (None, 2)):
        fused = OnlineStandardScaler(8, momentum=momentum, streams=streams)
        plain = OnlineStandardScaler(8, momentum=momentum, streams=streams, fused=False)
        assert fused.fused and not plain.fused
        for _ in range(30):
            x = torch.rand(streams or 1, 8, 9, 11, generator=g) * (
                torch.rand(streams or 1, 8, 9, 11, generator=g) < 0.2
            )
            assert torch.equal(fused(x), plain(x))
        for key, value in fused.state_dict().items():
            assert torch.equal(value, plain.state_dict()[key]), key


@needs_kernels
def test_spikes_by_column_gives_the_gather_path_bit_for_bit(one_thread):
    from snn_cl.nn.functional import spike_outer_sum

    g = torch.Generator().manual_seed(13)
    kernels = backend.load()
    for R, a, b, density in ((2255, 64, 200, 0.03), (63, 8, 200, 0.05), (40, 5, 9, 0.5)):
        spikes = (torch.rand(R, a, generator=g) < density).float() - (torch.rand(R, a, generator=g) < density).float()
        dense = torch.randn(R, b, generator=g)
        nnz = int(torch.count_nonzero(spikes))
        rows, offsets, values = kernels.spikes_by_column(spikes, nnz)
        r, c = spikes.nonzero().unbind(1)
        order = torch.argsort(c, stable=True)
        assert torch.equal(rows, r[order]) and torch.equal(values, spikes[r, c][order])
        assert torch.equal(offsets, torch.searchsorted(c[order], torch.arange(a)))
        for below in (1.0, 0.08):  # the gather path, and whichever the density picks
            by_kernel = spike_outer_sum(spikes, dense, sparse_below=below, nnz=nnz, kernels=kernels)
            assert torch.equal(by_kernel, spike_outer_sum(spikes, dense, sparse_below=below))
    with pytest.raises(RuntimeError, match="nonzero entries"):
        kernels.spikes_by_column(spikes, nnz + 1)


@needs_kernels
def test_sparse_error_layer_equals_the_float64_psc_and_push_pull_update(one_thread):
    net = ConvDLBP(
        20, 24, 2, 10, 5, 8, batch_size=2, init_std=0.3, sparse_kernels=True, generator=torch.Generator().manual_seed(3)
    )
    frames = _frames(12, (2, 2, 20, 24), 0.15, 4)
    for s in frames[:-1]:
        net(s)
    j0 = net.error_current.clone().double()
    v0, u0 = net.error_v_pos.clone().double(), net.error_v_neg_negated.clone().double()
    net(frames[-1])
    c = net.coding_spikes.double()
    gain, beta, q = net.psc_params.gain, net.psc_params.decay, net.spike_charge
    expected_j = beta * j0 + gain * q * c @ net.phi.double().t() - gain * net.patch_input().double()
    _close(net.error_current, expected_j, "error current")
    a, th = float(net.lif_params.alpha), float(net.lif_params.v_th)
    v, u = v0 + a * (net.error_current.double() - v0), u0 + a * (net.error_current.double() - u0)
    decided = ((v - th).abs() > 1e-5) & ((u + th).abs() > 1e-5)  # not within rounding of the threshold
    expected_e = (v >= th).double() - (u <= -th).double()
    assert float(net.error_spikes.abs().sum()) > 0
    assert torch.equal(net.error_spikes.double()[decided], expected_e[decided])


@needs_kernels
def test_sparse_trace_stdp_equals_the_dense_outer_products(one_thread, threads):
    g = torch.Generator().manual_seed(5)
    R, A, Bn = 37, 8, 150
    pre = (torch.rand(R, A, generator=g) < 0.2).float() * (2 * torch.randint(0, 2, (R, A), generator=g) - 1)
    post = (torch.rand(R, Bn, generator=g) < 0.25).float() * (2 * torch.randint(0, 2, (R, Bn), generator=g) - 1)
    x, y = torch.rand(R, A, generator=g), torch.rand(R, Bn, generator=g)
    p = STDPParameters()
    kernels = backend.load()
    results = []
    for n_threads in (1, 2):
        torch.set_num_threads(n_threads)
        y_new = y.clone()
        dw = kernels.trace_stdp_sparse_(pre, post, x, y_new, p.a_plus, p.a_minus * p.decay_minus, p.decay_minus)
        results.append((dw, y_new))
    expected = p.a_plus * post.double().t() @ x.double() - p.a_minus * p.decay_minus * y.double().t() @ pre.double()
    _close(results[0][0], expected, "dw")
    _close(results[0][1], p.decay_minus * y.double() + post.double(), "post trace")
    assert torch.equal(results[0][0], results[1][0]) and torch.equal(results[0][1], results[1][1])  # any thread count


@needs_kernels
def test_sparse_td_update_equals_the_convolution(one_thread):
    g = torch.Generator().manual_seed(6)
    dense = ConvDLBP(12, 12, 1, 6, 3, 4, batch_size=2, error_layer=False, init_std=0.3, generator=g)
    sparse = ConvDLBP(
        12,
        12,
        1,
        6,
        3,
        4,
        batch_size=2,
        error_layer=False,
        init_std=0.3,
        sparse_kernels=True,
        generator=torch.Generator().manual_seed(6),
    )
    tds = [TDFeedbackSynapse(net, strength=0.8) for net in (dense, sparse)]
    v = torch.randn(2, 4, 3, 3, generator=g)
    for s in _frames(30, (2, 1, 12, 12), 0.2, 7):
        phi_before = [dense.phi.clone(), sparse.phi.clone()]
        for net, td in zip((dense, sparse), tds):
            net.phi.copy_(phi_before[0])  # same weights, so only this step's update differs
            net(s)
            td(v)
        assert torch.equal(tds[0].td_spikes, tds[1].td_spikes)
        _close(sparse.phi - phi_before[0], dense.phi.double() - phi_before[0].double(), "TD update")


@needs_kernels
def test_direct_readout_equals_onednn_in_value_and_gradients():
    g = torch.Generator().manual_seed(8)
    onednn, direct = AttentionReadout(8, 4, generator=g), AttentionReadout(8, 4, direct=True)
    direct.load_state_dict(onednn.state_dict())
    x = torch.randn(2, 8, 7, 9, generator=g)
    target = torch.randn(2, 1, 7, 9, generator=g)
    outs = []
    for readout in (onednn, direct):
        leaf = x.clone().requires_grad_(True)
        ((readout(leaf) - target) ** 2).sum().backward()
        outs.append((readout(x).detach(), leaf.grad, readout.weight.grad, readout.bias.grad))
    reference = AttentionReadout(8, 4).double()
    reference.load_state_dict(onednn.state_dict())
    leaf = x.double().requires_grad_(True)
    ((reference(leaf) - target.double()) ** 2).sum().backward()
    expected = (reference(x.double()).detach(), leaf.grad, reference.weight.grad, reference.bias.grad)
    for what, fast, ref in zip(("logits", "grad T*", "grad Psi", "grad b"), outs[1], expected):
        _close(fast, ref, what)
    # float64 input falls back to oneDNN (the kernels are float32)
    assert reference.direct is False
    direct64 = AttentionReadout(8, 4, direct=True).double()
    direct64.load_state_dict(onednn.state_dict())
    assert torch.allclose(direct64(x.double()), expected[0])


@needs_kernels
def test_sparse_learner_stays_close_to_the_blas_path(one_thread):
    # the spike-driven learner (the default) is a different rounding of the same sums as the BLAS /
    # oneDNN one: over a short run the spikes agree while the dynamics have not yet amplified the rounding
    frames = _frames(25, (2, 40, 50), 0.08, 2)
    default, sparse = ContinualDetector(**SMALL, sparse_kernels=False), ContinualDetector(**SMALL)
    assert sparse.snn.sparse_kernels and sparse.readout.direct  # the default reaches both parts
    assert not (default.snn.sparse_kernels or default.readout.direct)
    phi0 = default.snn.phi.clone()
    a, b = _learn(default, frames), _learn(sparse, frames)
    agree = sum(float((x[0] == y[0]).float().mean()) for x, y in zip(a, b)) / len(a)
    assert agree > 0.99
    change = (default.snn.phi - phi0).double()
    err = float((sparse.snn.phi - default.snn.phi).abs().max())
    assert err < 1e-3 * float(change.abs().max()), (err, float(change.abs().max()))


# ------------------------------------------------------------------ the backend (snn_cl/nn/backend.py)
_NO_COMPILER = r"""
import sys, torch
from snn_cl.nn import ConvDLBP, backend

thread = backend.prebuild()
module = backend.load()  # races the thread: one of them tries the build, once
thread.join(timeout=300)
assert module is None and not thread.is_alive() and not backend.available()
g = torch.Generator().manual_seed(10)
frames = [torch.rand(2, 2, 20, 24, generator=g) < 0.15 for _ in range(10)]
nets = [ConvDLBP(20, 24, 2, 10, 5, 8, batch_size=2, init_std=0.3, fused=fused, sparse_kernels=sparse,
                 generator=torch.Generator().manual_seed(1)) for fused, sparse in ((False, False), (True, False),
                                                                                  (True, True))]
for s in frames:
    out = [net(s) for net in nets]
    assert all(torch.equal(out[0], o) for o in out[1:])
    assert all(torch.equal(nets[0].error_spikes, net.error_spikes) for net in nets[1:])
print("eager-ok", file=sys.stderr)
"""


def test_without_a_compiler_one_build_is_tried_with_a_warning_and_the_layers_run_eager(tmp_path):
    """The app starts the build in a thread (``prebuild``) while a kernel call may come: one build is
    tried, and where it fails (here: CXX names no compiler, in a fresh extension folder) one warning
    says so and every layer runs the eager kernels, with the eager results."""
    import os
    import subprocess
    import sys

    env = dict(
        os.environ,
        CXX=str(tmp_path / "no-such-compiler"),
        TORCH_EXTENSIONS_DIR=str(tmp_path / "ext"),
        PYTHONPATH=os.pathsep.join(p for p in sys.path if p),
        OMP_NUM_THREADS="1",
    )
    env.pop(backend.ENV, None)
    done = subprocess.run(
        [sys.executable, "-W", "always::RuntimeWarning", "-c", _NO_COMPILER],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stderr.count("snn_cl.nn: building the C++ kernels") == 1, done.stderr[-3000:]
    assert done.stderr.count("RuntimeWarning: snn_cl.nn: the C++ kernels could not be built") == 1, done.stderr[-3000:]
    assert "eager-ok" in done.stderr


def test_the_switch_turns_every_kernel_off_and_back(monkeypatch):
    monkeypatch.delenv(backend.ENV, raising=False)
    net = ConvDLBP(20, 24, 2, 10, 5, 8, batch_size=2, sparse_kernels=True)
    readout = AttentionReadout(8, 4, direct=True)
    x = torch.zeros(2, 8, 7, 9)
    assert backend.mode() == "auto"
    with backend.use("eager"):
        assert backend.mode() == "eager" and backend.load() is None and not backend.available()
        assert all(
            backend.kernels(m, family, x) is None
            for m, family in ((net, "exact"), (net, "spike"), (readout, "readout"))
        )
        with backend.use("auto"):
            assert backend.mode() == "auto"
        assert backend.mode() == "eager"
    assert backend.mode() == "auto"
    monkeypatch.setenv(backend.ENV, "eager")
    assert backend.mode() == "eager" and backend.kernels(net, "exact", x) is None
    with backend.use("auto"):  # the call wins over the variable
        assert backend.mode() == "auto"
    monkeypatch.setenv(backend.ENV, "gpu")
    with pytest.raises(ValueError, match="SNN_CL_KERNELS: expected one of auto, eager, got 'gpu'"):
        backend.mode()
    with pytest.raises(ValueError, match="backend.use: expected one of auto, eager"):
        backend.use("fast")
    with pytest.raises(ValueError, match="expected a family"):
        backend.kernels(net, "sparse", x)


@needs_kernels
def test_one_function_reads_the_module_flags(monkeypatch):
    """The per-module flags keep their meaning: fused (default) or sparse_kernels -> the exact passes
    (the TD synapse follows its network's); sparse_kernels -> the spike-driven ones; direct -> the
    readout's; CPU float32 tensors only (and bool spikes): float64 runs the eager kernels."""
    monkeypatch.delenv(backend.ENV, raising=False)
    x, x64 = torch.zeros(3), torch.zeros(3, dtype=torch.float64)
    default, eager = ConvDLBP(20, 24, 2, 10, 5, 8), ConvDLBP(20, 24, 2, 10, 5, 8, fused=False)
    sparse_only = ConvDLBP(20, 24, 2, 10, 5, 8, fused=False, sparse_kernels=True)
    module = backend.load()
    assert backend.kernels(default, "exact", x) is module and backend.kernels(default, "spike", x) is None
    assert backend.kernels(eager, "exact", x) is None
    assert backend.kernels(sparse_only, "exact", x) is module and backend.kernels(sparse_only, "spike", x) is module
    assert backend.kernels(sparse_only, "spike", x64) is None and backend.kernels(default, "exact", x64) is None
    assert backend.kernels(default, "exact", x.bool(), x) is module
    assert backend.kernels(AttentionReadout(8, 4), "readout", x) is None
    assert backend.kernels(AttentionReadout(8, 4, direct=True), "readout", x) is module
    assert backend.kernels(AttentionReadout(8, 4, direct=True), "readout", x64) is None
    assert backend.kernels(ContinualDetector(**SMALL, sparse_kernels=False).readout, "readout", x) is None
    assert backend.kernels(ContinualDetector(**SMALL).readout, "readout", x) is module  # the default


def test_the_build_name_follows_the_sources_content(tmp_path):
    import os
    import shutil

    csrc = tmp_path / "csrc"
    shutil.copytree(os.path.dirname(backend.source_paths()[0]), csrc)
    assert backend.build_name(str(csrc)) == backend.build_name()
    header = csrc / backend.HEADERS[0]
    header.write_text(header.read_text() + "\n// an edit\n")
    assert backend.build_name(str(csrc)) != backend.build_name()  # an edit builds a new extension beside


def test_kernel_isa_follows_the_avx2_settings_and_names_the_build(monkeypatch):
    monkeypatch.delenv("SNN_CL_KERNEL_ISA", raising=False)
    monkeypatch.delenv("ATEN_CPU_CAPABILITY", raising=False)
    assert backend.kernel_isa() == "native"
    native = backend.build_name()
    monkeypatch.setenv("ATEN_CPU_CAPABILITY", "avx2")
    assert backend.kernel_isa() == "avx2" and backend.build_name() != native  # another extension, not a mix
    monkeypatch.setenv("SNN_CL_KERNEL_ISA", "native")
    assert backend.kernel_isa() == "native" and backend.build_name() == native
    monkeypatch.setenv("SNN_CL_KERNEL_ISA", "avx512")
    with pytest.raises(ValueError, match="SNN_CL_KERNEL_ISA: expected native or avx2"):
        backend.kernel_isa()


def test_set_threads_limits_the_blas_and_openmp_pools_too():
    """``threads=n`` (runtime.set_threads) holds numpy's / scipy's / scikit-learn's pools to n as well
    (threadpoolctl), not only torch's intra-op threads."""
    import threadpoolctl

    from snn_cl import runtime

    before, active = torch.get_num_threads(), runtime.thread_policy_active()
    try:
        runtime.set_threads(1)
        pools = threadpoolctl.threadpool_info()
        assert pools and all(pool["num_threads"] == 1 for pool in pools)
        assert torch.get_num_threads() == 1
    finally:
        threadpoolctl.threadpool_limits(limits=before)
        runtime.set_threads(before)
        if active:
            runtime.use_thread_policy()
