"""Keeping subnormal floats out of the hot loop.

Every state variable here decays geometrically when its input is silent (PSC currents by
e^{-dt/tau_s} = 0.61 per step, STDP traces by 0.78 / 0.54, membranes towards their current). After
~150-200 silent steps float32 values become subnormal, and subnormal arithmetic is slow on x86
(measured at the paper size, 1 % input: 8.6 ms/step for the first 100 steps, 22 ms/step after 200
steps; 8.4 ms/step throughout with flush-to-zero). Rather than changing the process-wide FTZ/DAZ CPU
flags (a side effect on all other code, and per thread), the owners of the state call
:func:`flush_tiny_` every ``FLUSH_EVERY = 64`` steps: magnitudes below ``TINY = 2**-60 ~ 8.7e-19``
become exactly 0. The threshold is chosen so that nothing can decay from it into the subnormal range
(< 2**-126) between two flushes: the fastest decay, 0.54 per step, needs 74 steps. 8.7e-19 is 17
orders of magnitude below the threshold mu = 0.15 and below the float32 rounding unit of any value
above 1e-11, so the flush changes no spike or weight in practice (it is nonetheless a deviation from
the exact recursion for those tiny values, documented in docs/model.md, "Subnormals"). The schedule
depends only on the saved step counters, so stop/resume stays bit-identical.
"""

from __future__ import annotations

from contextlib import contextmanager

import torch

TINY = 2.0**-60
FLUSH_EVERY = 64


@torch.no_grad()
def flush_tiny_(*tensors: torch.Tensor, threshold: float = TINY) -> None:
    """Set entries with ``|x| < threshold`` to zero, in place (floating tensors only)."""
    for t in tensors:
        if t.is_floating_point() and t.numel():
            t.masked_fill_(t.abs() < threshold, 0.0)


@torch.no_grad()
def flush_tiny_due_(step: torch.Tensor, *tensors: torch.Tensor, threshold: float = TINY) -> None:
    """:func:`flush_tiny_` where ``step`` (a step count, a 0-d tensor) is a multiple of
    ``FLUSH_EVERY``, with no branch on its value: the form ``torch.compile`` traces (the same values)."""
    due = step % FLUSH_EVERY == 0
    for t in tensors:
        if t.is_floating_point() and t.numel():
            t.masked_fill_(due & (t.abs() < threshold), 0.0)


@contextmanager
def single_threaded():
    """Run the enclosed torch calls on one intra-op thread, then restore the thread count.

    For products whose rounding depends on the thread count: MKL splits some small products over
    its threads differently from one thread (the 64 x 64 Gram matrix Phi^T Phi, a sum over
    N = 1800, and the lateral ``[P, M] x [M, M]`` product), so their last bits changed with
    ``torch.set_num_threads`` (measured: 6e-8 and 1e-6 apart, enough for two runs to part).  One
    thread gives the same bits whatever the process uses (and was faster on a loaded machine:
    the Gram matrix took 0.1 ms on one thread and 8 ms on two).  Setting the count costs < 1 us.
    """
    threads = torch.get_num_threads()
    if threads == 1:
        yield
        return
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)
