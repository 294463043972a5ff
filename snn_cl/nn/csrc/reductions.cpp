// Exact replacements of two torch reductions on the learner's path (bit-identical, tested).
#include "kernels.h"
#include <algorithm>
#include <vector>

// ------------------------------------------------------------------ exact: Welford variance per row
// The population variance of each row of a float64 [C, n] tensor, the value torch.var(dim=1,
// correction=0) gives: ATen reduces each row sequentially with Welford's update (WelfordOps:
// delta = x - mean; mean += delta / k; m2 += delta * (x - mean); var = m2 / n), one division per
// element on one dependency chain.  Here the same operations, rounding by rounding (no fma: built
// with -ffp-contract=off), run for CB rows side by side, so the divisions of different rows overlap
// (vectorised across rows); each row is still one thread's sequential sum, for any thread count.
constexpr int64_t CB = 8;

torch::Tensor welford_var(torch::Tensor x) {
  TORCH_CHECK(x.scalar_type() == at::kDouble && x.is_contiguous() && x.dim() == 2,
              "welford_var: expected a contiguous float64 tensor [C, n]");
  const int64_t C = x.size(0), n = x.size(1);
  TORCH_CHECK(n > 0, "welford_var: expected n > 0 samples per row");
  auto out = torch::empty({C}, x.options());
  const double* X = x.data_ptr<double>();
  double* V = out.data_ptr<double>();
  at::parallel_for(0, (C + CB - 1) / CB, 1, [&](int64_t b0, int64_t b1) {
    for (int64_t blk = b0; blk < b1; ++blk) {
      const int64_t c0 = blk * CB, nc = std::min(CB, C - c0);
      double mean[CB] = {0}, m2[CB] = {0};
      const double* rows = X + c0 * n;
      if (nc == CB) {
        for (int64_t k = 0; k < n; ++k) {
          const double nf = static_cast<double>(k + 1);
          #pragma omp simd
          for (int64_t c = 0; c < CB; ++c) {
            const double v = rows[c * n + k];
            const double delta = v - mean[c];
            mean[c] = mean[c] + delta / nf;
            m2[c] = m2[c] + delta * (v - mean[c]);
          }
        }
      } else {
        for (int64_t c = 0; c < nc; ++c)
          for (int64_t k = 0; k < n; ++k) {
            const double v = rows[c * n + k], nf = static_cast<double>(k + 1);
            const double delta = v - mean[c];
            mean[c] = mean[c] + delta / nf;
            m2[c] = m2[c] + delta * (v - mean[c]);
          }
      }
      for (int64_t c = 0; c < nc; ++c) V[c0 + c] = m2[c] / static_cast<double>(n);
    }
  });
  return out;
}

// ------------------------------------------------------------------ exact: spikes grouped by column
// The nonzero entries of a float32 [R, a] spike matrix grouped by column, rows increasing inside a
// column: (rows [nnz], column starts [a], values [nnz]), the integers and values that nonzero(),
// a stable argsort by column and searchsorted give (spike_outer_sum's gather path), by one counting
// sort.  nnz >= 0 is the caller's count of nonzero entries (the layer's push-pull kernel counts them).
std::vector<torch::Tensor> spikes_by_column(torch::Tensor spikes, int64_t nnz) {
  check_float_contiguous("spikes_by_column", {spikes});
  TORCH_CHECK(spikes.dim() == 2, "spikes_by_column: expected a [R, a] tensor");
  const int64_t R = spikes.size(0), A = spikes.size(1);
  const float* S = spikes.data_ptr<float>();
  std::vector<int64_t> start(A + 1, 0);
  for (int64_t r = 0; r < R; ++r)
    for (int64_t i = 0; i < A; ++i) start[i + 1] += S[r * A + i] != 0.f;
  for (int64_t i = 0; i < A; ++i) start[i + 1] += start[i];
  TORCH_CHECK(start[A] == nnz, "spikes_by_column: expected ", nnz, " nonzero entries, found ", start[A]);
  auto rows = torch::empty({nnz}, torch::kLong), offsets = torch::empty({A}, torch::kLong),
       values = torch::empty({nnz}, spikes.options());
  int64_t *RW = rows.data_ptr<int64_t>(), *OF = offsets.data_ptr<int64_t>();
  float* VL = values.data_ptr<float>();
  std::copy(start.begin(), start.end() - 1, OF);
  for (int64_t r = 0; r < R; ++r)
    for (int64_t i = 0; i < A; ++i) {
      const float s = S[r * A + i];
      if (s != 0.f) {
        const int64_t pos = start[i]++;
        RW[pos] = r;
        VL[pos] = s;
      }
    }
  return {rows, offsets, values};
}
