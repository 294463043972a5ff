// The TD synapse: its trace steps (exact) and its spike-driven update of Phi (opt-in).
#include "kernels.h"
#include <cmath>

// ------------------------------------------------------------------ exact: trace steps of the TD synapse
// x <- x * g_plus + s; y <- y * g_minus; z = a_plus * x - a_minus * y (when given); y <- y + s:
// the arithmetic, rounding by rounding, of the eager mul_ / add_ / sub sequence it replaces
// (built with -ffp-contract=off, so no product and sum are fused into one rounding).
void trace_step_(torch::Tensor s, torch::Tensor x, torch::Tensor y, c10::optional<torch::Tensor> z,
                 double g_plus, double g_minus, double a_plus, double a_minus) {
  check_float_contiguous("trace_step_", {s, x, y});
  const int64_t n = s.numel();
  TORCH_CHECK(x.numel() == n && y.numel() == n, "trace_step_: expected tensors of equal size");
  float* Z = nullptr;
  if (z.has_value()) {
    check_float_contiguous("trace_step_", {*z});
    TORCH_CHECK(z->numel() == n, "trace_step_: expected tensors of equal size");
    Z = z->data_ptr<float>();
  }
  const float* S = s.data_ptr<float>();
  float *X = x.data_ptr<float>(), *Y = y.data_ptr<float>();
  const float gp = g_plus, gm = g_minus, ap = a_plus, am = a_minus;
  at::parallel_for(0, n, 1 << 16, [&](int64_t begin, int64_t end) {
    #pragma omp simd
    for (int64_t i = begin; i < end; ++i) {
      float xi = X[i] * gp;
      xi = xi + S[i];
      const float yd = Y[i] * gm;
      if (Z) Z[i] = ap * xi - am * yd;
      X[i] = xi;
      Y[i] = yd + S[i];
    }
  });
}

// TD terms (eqs. firstlololffff, stdprew1):
//   dw[n, m] = sum_{active pairs (r, n)} z_u[r, m] + sum_{r, m : u[r, m] != 0} u[r, m] z_s_patch(r)[n]
// with n = (c, ky, kx), z_s [B, C, H, W] per pixel, patch r = b * P + (iy * Dy + ix) at (d iy, d ix).
torch::Tensor td_sparse_update(torch::Tensor pairs, torch::Tensor z_u, torch::Tensor u, torch::Tensor z_s,
                               int64_t Dy, int64_t l, int64_t d) {
  check_float_contiguous("td_sparse_update", {z_u, u, z_s});
  TORCH_CHECK(pairs.scalar_type() == at::kLong && pairs.is_contiguous(), "td_sparse_update: expected int64 pairs");
  const int64_t R = z_u.size(0), M = z_u.size(1), B = z_s.size(0), C = z_s.size(1), H = z_s.size(2),
                W = z_s.size(3), N = C * l * l, P = R / B, n_pairs = pairs.numel();
  auto dw = torch::zeros({N, M}, z_u.options());
  auto dw_t = torch::zeros({M, N}, z_u.options());
  float *DW = dw.data_ptr<float>(), *DT = dw_t.data_ptr<float>();
  const float *ZU = z_u.data_ptr<float>(), *UU = u.data_ptr<float>(), *ZS = z_s.data_ptr<float>();
  const int64_t* PR = pairs.data_ptr<int64_t>();
  // post s, pre u: each active input adds its patch's z_u row; threads own ranges of n
  at::parallel_for(0, N, 128, [&](int64_t n0, int64_t n1) {
    for (int64_t q = 0; q < n_pairs; ++q) {
      const int64_t r = PR[q] / N, n = PR[q] - r * N;
      if (n < n0 || n >= n1) continue;
      float* D = DW + n * M;
      const float* Z = ZU + r * M;
      #pragma omp simd
      for (int64_t m = 0; m < M; ++m) D[m] += Z[m];
    }
  });
  // post u, pre s: each TD spike adds its patch's z_s, signed; threads own kernels m
  at::parallel_for(0, M, 1, [&](int64_t m0, int64_t m1) {
    for (int64_t m = m0; m < m1; ++m) {
      float* D = DT + m * N;
      for (int64_t r = 0; r < R; ++r) {
        const float s = UU[r * M + m];
        if (s == 0.f) continue;
        const int64_t b = r / P, p = r - b * P, iy = p / Dy, ix = p - iy * Dy;
        for (int64_t c = 0; c < C; ++c)
          for (int64_t ky = 0; ky < l; ++ky) {
            const float* S = ZS + ((b * C + c) * H + d * iy + ky) * W + d * ix;
            float* Dn = D + (c * l + ky) * l;
            #pragma omp simd
            for (int64_t kx = 0; kx < l; ++kx) Dn[kx] = std::fma(s, S[kx], Dn[kx]);
          }
      }
    }
  });
  for (int64_t n = 0; n < N; ++n)
    for (int64_t m = 0; m < M; ++m) DW[n * M + m] += DT[m * N + n];
  return dw;
}
