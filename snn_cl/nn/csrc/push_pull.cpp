// The push-pull LIF update of the coding and error layers (and of the TD synapse's LIF).
#include "kernels.h"
#include <atomic>
#include <cmath>

// ------------------------------------------------------------------ bit-identical: push-pull LIF
// push-pull LIF step over float32 membranes/current; e = z_pos - z_neg as float32 or bfloat16
// with count_spikes, also returns the number of entries with e != 0 (a separate loop: the reduction
// in the update loop made it 3x slower)
template <typename out_t>
int64_t lif_pp_kernel(const float* J, float* V, float* U, out_t* E, int64_t n, float a, float t, bool count_spikes) {
  std::atomic<int64_t> spikes{0};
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
    if (count_spikes) {
      int64_t count = 0;
      for (int64_t i = begin; i < end; ++i) count += static_cast<float>(E[i]) != 0.f;
      spikes += count;
    }
  });
  return spikes;
}

int64_t lif_pp_fused_(torch::Tensor j, torch::Tensor v_pos, torch::Tensor v_neg_negated, torch::Tensor e,
                      double alpha, double v_th, bool count_spikes) {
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
    return lif_pp_kernel<float>(j.data_ptr<float>(), v_pos.data_ptr<float>(), v_neg_negated.data_ptr<float>(),
                                e.data_ptr<float>(), n, a, t, count_spikes);
  } else if (e.scalar_type() == at::kBFloat16) {
    return lif_pp_kernel<c10::BFloat16>(j.data_ptr<float>(), v_pos.data_ptr<float>(),
                                        v_neg_negated.data_ptr<float>(), e.data_ptr<c10::BFloat16>(), n, a, t,
                                        count_spikes);
  }
  TORCH_CHECK(false, "lif_pp_fused_: expected float32 or bfloat16 spikes");
  return 0;
}
