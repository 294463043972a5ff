"""Optional fused C++ kernel for the error layer's push-pull update (``ConvDLBP(fused=True)``).

One pass over the ``P x N`` pairs instead of six eager kernels (2 ``lerp_``, 2 compares, 2 resets)
plus the signed-spike subtraction: measured 0.97 ms vs 2.53 ms per step at the paper size, 1 thread.
The arithmetic is ATen's vectorised ``lerp`` (``fma(w, end - start, start)``), the same compare and
the same ``v - v * z`` reset, so it is bit-identical to :func:`snn_cl.nn.functional.lif_pp_step_`
(tested; ``std::fma`` is correctly rounded with or without hardware FMA, ``-march=native`` makes it
the hardware instruction: without it the software fma made the kernel 10x slower). Built once with
``torch.utils.cpp_extension.load_inline`` (~30 s, cached afterwards in torch's extension directory); if no compiler is available :func:`load` returns None and the network
falls back to the eager kernels with a warning.
"""
from __future__ import annotations

import warnings

_SOURCE = r"""
#include <torch/extension.h>
#include <cmath>
#include <ATen/Parallel.h>

// push-pull LIF step over float32 membranes/current; e = z_pos - z_neg as float32 or bfloat16
template <typename out_t>
void lif_pp_kernel(const float* J, float* V, float* U, out_t* E, int64_t n, float a, float t) {
  // torch's own thread pool (respects torch.set_num_threads), vectorised inner loop
  at::parallel_for(0, n, 1 << 16, [&](int64_t begin, int64_t end) {
    #pragma omp simd
    for (int64_t i = begin; i < end; ++i) {
      const float v = std::fma(a, J[i] - V[i], V[i]);
      const float u = std::fma(a, J[i] - U[i], U[i]);
      const float zp = v >= t ? 1.f : 0.f;
      const float zn = u <= -t ? 1.f : 0.f;
      V[i] = v - v * zp;
      U[i] = u - u * zn;
      E[i] = static_cast<out_t>(zp - zn);
    }
  });
}

void lif_pp_fused_(torch::Tensor j, torch::Tensor v_pos, torch::Tensor v_neg_negated, torch::Tensor e,
                   double alpha, double v_th) {
  TORCH_CHECK(j.is_contiguous() && v_pos.is_contiguous() && v_neg_negated.is_contiguous() && e.is_contiguous(),
              "lif_pp_fused_: expected contiguous tensors");
  TORCH_CHECK(j.scalar_type() == at::kFloat && v_pos.scalar_type() == at::kFloat &&
              v_neg_negated.scalar_type() == at::kFloat,
              "lif_pp_fused_: expected float32 current and membranes");
  const int64_t n = j.numel();
  TORCH_CHECK(v_pos.numel() == n && v_neg_negated.numel() == n && e.numel() == n,
              "lif_pp_fused_: expected tensors of equal size");
  const float a = static_cast<float>(alpha), t = static_cast<float>(v_th);
  if (e.scalar_type() == at::kFloat) {
    lif_pp_kernel<float>(j.data_ptr<float>(), v_pos.data_ptr<float>(), v_neg_negated.data_ptr<float>(),
                         e.data_ptr<float>(), n, a, t);
  } else if (e.scalar_type() == at::kBFloat16) {
    lif_pp_kernel<c10::BFloat16>(j.data_ptr<float>(), v_pos.data_ptr<float>(), v_neg_negated.data_ptr<float>(),
                                 e.data_ptr<c10::BFloat16>(), n, a, t);
  } else {
    TORCH_CHECK(false, "lif_pp_fused_: expected float32 or bfloat16 spikes");
  }
}
"""

_MODULE = None
_FAILED = False


def _cpu_tag() -> str:
    """A short hash of this CPU's model and instruction-set flags.

    The kernel is built with ``-march=native``; naming the extension after the CPU keeps a torch
    extension cache shared between different machines (a network home, a container image) from
    loading a binary built for instructions this CPU lacks.
    """
    import hashlib
    import platform

    info = platform.machine() + platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            info += "".join(line for line in f if line.startswith(("model name", "flags")))
    except OSError:
        pass
    return hashlib.sha1(info.encode()).hexdigest()[:10]


def load():
    """The compiled extension module (built on first call), or None if it cannot be built."""
    global _MODULE, _FAILED
    if _MODULE is not None or _FAILED:
        return _MODULE
    try:
        from torch.utils.cpp_extension import load_inline

        _MODULE = load_inline(f"snn_cl_lif_pp_fused_{_cpu_tag()}", cpp_sources=_SOURCE, functions=["lif_pp_fused_"],
                              extra_cflags=["-O3", "-march=native", "-fopenmp-simd"], verbose=False)
    except Exception as exc:  # no compiler, no headers, ...: fall back to the eager kernels
        _FAILED = True
        warnings.warn(f"snn_cl.nn: the fused error-layer kernel could not be built ({exc}); "
                      "using the eager kernels", RuntimeWarning)
    return _MODULE
