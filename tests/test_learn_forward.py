"""The detector as a torch module: ``forward`` over time-major sequences, batches of independent
streams (a batch of B equals B single runs), labels dense or sparse, dtypes and devices, state."""

from __future__ import annotations

import math

import pytest
import torch

from snn_cl.learn import ContinualDetector
from snn_cl.nn import backend
from snn_cl.nn.readout import OnlineStandardScaler

# 40 x 50 input, 10 x 10 kernels at stride 5 -> 7 x 9 cells, 8 kernels, 4 x 4 readout
SMALL = dict(height=40, width=50, kernel_size=10, stride=5, n_kernels=8, readout_kernel=4, init_std=0.05)
GRID = (7, 9)


def _spikes(steps, streams=None, density=0.06, seed=0):
    g = torch.Generator().manual_seed(seed)
    lead = (steps,) if streams is None else (steps, streams)
    return torch.rand(*lead, 2, 40, 50, generator=g) < density


def _label(rows=slice(2, 5), cols=slice(3, 6)):
    y = torch.zeros(GRID)
    y[rows, cols] = 1.0
    return y


NONE = torch.full(GRID, math.nan)  # "no new label for this stream at this step"


def _stream_labels(T):
    """Sparse labels of three streams: their own maps, one stream without a label at step 20 and
    one whose label holds no person (its readout frozen while Phi learns)."""
    out = {}
    for t in range(0, T, 10):
        out[t] = torch.stack([_label(), NONE if t == 20 else _label(slice(1, 3), slice(5, 8)), torch.zeros(GRID)])
    return out


def _assert_same_state(a: torch.nn.Module, b: torch.nn.Module):
    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys()
    for key in sa:
        assert torch.equal(sa[key], sb[key]), key


def _assert_same_adam(a: ContinualDetector, b: ContinualDetector, stepped: bool = True):
    sa, sb = a.optimizer.state_dict()["state"], b.optimizer.state_dict()["state"]
    assert sa.keys() == sb.keys() and bool(sa) == stepped
    for i in sa:
        for name in sa[i]:
            assert torch.equal(torch.as_tensor(sa[i][name]), torch.as_tensor(sb[i][name])), (i, name)


def test_forward_is_the_step_loop_with_sparse_or_dense_labels(one_thread):
    x = _spikes(45)
    label_steps = {0: _label(), 20: _label(slice(1, 4)), 40: torch.zeros(GRID)}
    by_step = ContinualDetector(**SMALL)
    maps = torch.stack([by_step.step(x[t], label_steps.get(t)) for t in range(45)])

    sparse = ContinualDetector(**SMALL)
    out = sparse(x, labels=label_steps)
    assert out.shape == (45, *GRID) and out.dtype == torch.float32 and not out.requires_grad
    assert torch.equal(out, maps)
    _assert_same_state(sparse, by_step)
    _assert_same_adam(sparse, by_step)

    dense_labels = NONE.expand(45, *GRID).clone()  # NaN maps: no new label at that step
    for t, y in label_steps.items():
        dense_labels[t] = y
    dense = ContinualDetector(**SMALL)
    assert torch.equal(dense(x, dense_labels), maps)
    _assert_same_state(dense, by_step)


def test_forward_continues_across_calls_and_reset_starts_again(one_thread):
    x, labels = _spikes(40), {0: _label(), 25: _label(slice(3, 6))}
    whole = ContinualDetector(**SMALL)
    straight = whole(x, labels)
    chunked = ContinualDetector(**SMALL)
    first = chunked(x[:25], {0: labels[0]})
    second = chunked(x[25:], {0: labels[25]})  # steps count from the chunk's start
    assert torch.equal(torch.cat([first, second]), straight)
    _assert_same_state(chunked, whole)
    chunked.eval().reset_state()
    again = ContinualDetector(**SMALL).eval()
    again.load_state_dict(chunked.state_dict())
    assert torch.equal(chunked(x), again(x))


def test_a_batch_of_three_learners_equals_three_single_runs(one_thread):
    T = 50
    x, labels = _spikes(T, streams=3, seed=1), _stream_labels(T)
    batched = ContinualDetector(**SMALL, streams=3)
    out = batched(x, labels)
    assert out.shape == (T, 3, *GRID)
    for b in range(3):
        alone = ContinualDetector(**SMALL)
        mine = {t: maps[b] for t, maps in labels.items() if not torch.isnan(maps[b]).all()}
        assert torch.equal(alone(x[:, b], mine), out[:, b]), b
        # each stream learnt on its own: its Phi, W~, readout, scaler, traces and Adam
        _assert_same_state(batched.stream(b), alone)
        _assert_same_adam(batched.stream(b), alone, stepped=b != 2)  # stream 2's labels hold no person
    phi = [batched.stream(b).snn.phi for b in range(3)]
    assert not torch.equal(phi[0], phi[1]) and not torch.equal(phi[1], phi[2])
    # one step of the batch: [B, C, H, W] in, [B, D_x, D_y] out, labels per stream or NaN
    nxt = _spikes(1, streams=3, seed=9)[0]
    step_labels = torch.stack([_label(), NONE, torch.zeros(GRID)])
    copies = [ContinualDetector(**SMALL) for _ in range(3)]
    for b, copy in enumerate(copies):
        copy.load_checkpoint_state(batched.stream(b).checkpoint_state())
    got = batched.step(nxt, step_labels)
    assert got.shape == (3, *GRID)
    for b, copy in enumerate(copies):
        assert torch.equal(copy.step(nxt[b], None if b == 1 else step_labels[b]), got[b])
    assert isinstance(batched.last_stats, list) and len(batched.last_stats) == 3


@pytest.mark.parametrize("mode", ["eval", "train"])
def test_a_batched_inference_network_equals_single_runs(mode, one_thread):
    learner = ContinualDetector(**SMALL)
    learner(_spikes(30, seed=2), {0: _label()})
    batched = getattr(learner.export_inference(streams=3), mode)()  # train(): the scaler adapts per stream
    assert batched.snn.batch_size == 3  # the streams in the batch dimension of one network
    x = _spikes(40, streams=3, seed=3)
    out = batched(x)
    for b in range(3):
        alone = getattr(learner.export_inference(), mode)()
        assert torch.equal(alone(x[:, b]), out[:, b]), b
        if mode == "train":
            assert torch.equal(alone.scaler.mean, batched.scaler.mean[b])
            assert torch.equal(alone.scaler.var, batched.scaler.var[b])
    if mode == "train":
        assert not torch.equal(batched.scaler.mean[0], batched.scaler.mean[1])


def test_per_stream_scaler_statistics_equal_one_scaler_per_stream():
    g = torch.Generator().manual_seed(0)
    for momentum in (None, 0.1):
        shared = OnlineStandardScaler(4, momentum=momentum, streams=3)
        alone = [OnlineStandardScaler(4, momentum=momentum) for _ in range(3)]
        for _ in range(5):
            x = torch.randn(3, 4, 5, 6, generator=g, dtype=torch.float64)
            y = shared(x)
            for b in range(3):
                assert torch.equal(alone[b](x[b : b + 1]), y[b : b + 1])
        for b in range(3):
            assert torch.equal(shared.mean[b], alone[b].mean) and torch.equal(shared.var[b], alone[b].var)
            assert int(shared.count[b]) == int(alone[b].count) == 5 * 30
    with pytest.raises(ValueError, match=r"\[S = 3, C = 4"):
        OnlineStandardScaler(4, streams=3)(torch.zeros(2, 4, 5))


def test_state_dict_round_trip_of_a_batch_resumes_bit_for_bit(one_thread):
    T = 40
    x, labels = _spikes(T, streams=2, seed=4), {t: m[:2] for t, m in _stream_labels(T).items()}
    straight = ContinualDetector(**SMALL, streams=2)
    whole = straight(x, labels)
    first = ContinualDetector(**SMALL, streams=2)
    head = first(x[:17], {t: m for t, m in labels.items() if t < 17})
    saved = first.checkpoint_state()
    resumed = ContinualDetector(**SMALL, streams=2)
    resumed.load_checkpoint_state(saved)
    tail = resumed(x[17:], {t - 17: m for t, m in labels.items() if t >= 17})
    assert torch.equal(torch.cat([head, tail]), whole)
    _assert_same_state(resumed, straight)
    for b in range(2):
        _assert_same_adam(resumed.stream(b), straight.stream(b))
    with pytest.raises(ValueError, match="holds 2 stream.*streams=2"):
        ContinualDetector(**SMALL, streams=3).load_checkpoint_state(saved)
    with pytest.raises(ValueError, match=r"det.stream\(b\)"):
        straight.export_inference()
    assert straight.stream(1).export_inference().n_streams == 1


def test_detectors_loaded_from_a_live_detectors_state_learn_on_their_own(one_thread):
    # the state of a running detector, loaded in memory into two others (a fork, no file between):
    # each continues with moments and step counts of its own, and the source is untouched
    T = 30
    x, labels = _spikes(T, seed=6), {0: _label(), 15: _label(slice(1, 4), slice(2, 5))}
    source = ContinualDetector(**SMALL)
    source(x[:10], {0: labels[0]})
    state = source.checkpoint_state()
    adam_before = [{k: torch.as_tensor(v).clone() for k, v in s.items()} for s in source.optimizer.state.values()]
    forks = [ContinualDetector(**SMALL) for _ in range(2)]
    for fork in forks:
        fork.load_checkpoint_state(state)
    tails = [fork(x[10:], {5: labels[15]}) for fork in forks]
    assert torch.equal(tails[0], tails[1])
    _assert_same_adam(forks[0], forks[1])
    for saved, now in zip(adam_before, source.optimizer.state.values()):
        for key, value in saved.items():
            assert torch.equal(value, torch.as_tensor(now[key])), key


def test_an_inference_file_of_a_batch_keeps_its_streams(tmp_path, one_thread):
    from snn_cl.learn import load_inference, save_inference

    batch = ContinualDetector(**SMALL).export_inference(streams=3).train()
    batch(_spikes(20, streams=3, seed=8))  # per-stream statistics
    loaded = load_inference(save_inference(batch.eval(), tmp_path / "batch.pt"))
    assert loaded.n_streams == 3 and torch.equal(loaded.scaler.mean, batch.scaler.mean)
    batch.reset_state()
    x = _spikes(15, streams=3, seed=9)
    assert torch.equal(loaded(x), batch(x))


def test_float64_runs_end_to_end_on_the_eager_kernels(one_thread):
    x, labels = _spikes(30, seed=5), {0: _label(), 15: _label(slice(0, 3))}
    single = ContinualDetector(**SMALL)(x, labels)
    det = ContinualDetector(**SMALL).double()
    double = det(x, labels)
    assert double.dtype == torch.float64 and det.snn.phi.dtype == torch.float64
    assert det.scaler.mean.dtype == torch.float64
    with backend.use("eager"):  # float64 never reaches the C++ kernels: the same bits without them
        eager = ContinualDetector(**SMALL).double()(x, labels)
    assert torch.equal(double, eager)
    torch.testing.assert_close(double.float(), single, rtol=0, atol=1e-4)
    # mid-run: Adam's moments follow the parameters, the scaler keeps its float64 statistics
    det.float()
    assert det.readout.weight.dtype == torch.float32 and det.scaler.var.dtype == torch.float64
    moments = det.optimizer.state[det.readout.weight]
    assert moments["exp_avg"].dtype == torch.float32 and moments["exp_avg_sq"].dtype == torch.float32
    det(x[:10], {0: _label()})
    det.double()(x[:10], {0: _label()})
    inference = det.export_inference()
    assert inference.readout.weight.dtype == torch.float64
    det.eval().reset_state()
    torch.testing.assert_close(inference(x), det(x), rtol=0, atol=0)


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
def test_half_precision_is_refused_with_one_line(dtype):
    det = ContinualDetector(**SMALL).to(dtype)
    with pytest.raises(TypeError, match=f"expected float32 or float64.*got {dtype}.*use .float"):
        det(_spikes(3))
    with pytest.raises(TypeError, match="ContinualDetector.step"):
        det.step(_spikes(1)[0])
    assert det.scaler.mean.dtype == torch.float64  # the statistics are not cast


def test_the_meta_device_is_refused_before_any_work():
    det = ContinualDetector(**SMALL).to("meta")
    assert det.snn.phi.device.type == "meta" and det.optimizer is not None
    with pytest.raises(ValueError, match="CPU or a CUDA device, got meta.*no values"):
        det(_spikes(3))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_on_a_cuda_device_the_eager_kernels_give_the_cpu_maps(one_thread):
    x, labels = _spikes(30, streams=2, seed=6), {0: torch.stack([_label(), _label(slice(1, 3))])}
    with backend.use("eager"):
        cpu = ContinualDetector(**SMALL, streams=2).double()(x, labels)
    gpu = ContinualDetector(**SMALL, streams=2).double().cuda()(x.cuda(), labels)
    assert gpu.device.type == "cuda"
    torch.testing.assert_close(gpu.cpu(), cpu, rtol=0, atol=1e-9)


def test_bad_input_gets_one_line_before_any_work():
    det = ContinualDetector(**SMALL)
    with pytest.raises(ValueError, match=r"time-major spikes \[T, B, C, H, W\] = \[T, 1, 2, 40, 50\].*one frame"):
        det(_spikes(1)[0])
    with pytest.raises(ValueError, match="runs 1 stream; build one with streams=3"):
        det(_spikes(4, streams=3))
    with pytest.raises(ValueError, match=r"binary spikes.*e.g. 2.*counts > 0"):
        det(_spikes(4).float() * 2)
    with pytest.raises(ValueError, match=r"labels \[T, D_x, D_y\] = \[4, 7, 9\]"):
        det(_spikes(4), torch.zeros(4, 9, 7))
    with pytest.raises(ValueError, match=r"label steps as ints in \[0, 4\), got 4"):
        det(_spikes(4), {4: _label()})
    partly = _label()
    partly[0, 0] = math.nan
    with pytest.raises(ValueError, match="partly NaN map at step 1"):
        det(_spikes(4), {1: partly})
    with pytest.raises(ValueError, match=r"0 and 1 .*got 0.5 at step 0"):
        det(_spikes(4), {0: _label() * 0.5})
    assert int(det.steps) == 0  # nothing ran
    batch = ContinualDetector(**SMALL, streams=2)
    with pytest.raises(ValueError, match=r"\[T, B, C, H, W\] = \[T, 2, 2, 40, 50\], got \[4, 2, 40, 50\]"):
        batch(_spikes(4))
    with pytest.raises(ValueError, match=r"label maps of shape \[2, 7, 9\] at step 0"):
        batch(_spikes(4, streams=2), {0: _label()})
    with pytest.raises(ValueError, match="expected streams to be a positive int"):
        ContinualDetector(**SMALL, streams=0)
    with pytest.warns(UserWarning, match="labels are ignored in eval"):
        det.eval()(_spikes(2), {0: _label()})
    built = ContinualDetector(**SMALL, learning_state=False)  # an inference network built directly
    with pytest.warns(UserWarning, match="by an inference network"):
        assert built(_spikes(3), {0: _label()}).shape == (3, *GRID)
