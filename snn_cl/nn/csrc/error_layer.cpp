// The spike-driven error layer (opt-in, ConvDLBP(sparse_kernels=True)).
#include "kernels.h"
#include <algorithm>
#include <cmath>
#include <vector>
#if defined(__AVX512F__)
#include <immintrin.h>
#endif

// ------------------------------------------------------------------ spike-driven (opt-in)
// Error layer (eq. eerr with the PSC), per patch row r and column n:
//   J <- beta J, then + alpha c[r, m] phi_t[m, n] for each coding spike m of the row (m ascending),
//   then - gain where the input (r, n) is active; then the push-pull update with the arithmetic of
//   lif_pp_kernel.  Rows are taken in blocks of RB, columns in chunks of NB, so that the chunk of
//   phi_t (M x NB) stays in L1 while the block's rows stream through once.
constexpr int64_t NB = 128, RB = 8;

// acc[i] += coef[q] * PT[idx[q], n0 + i] for the row's spikes q in order, i < len (acc: beta J on entry)
static inline void spike_columns(float* acc, const float* PT, int64_t N, const int64_t* idx, const float* coef,
                                 int64_t k, int64_t n0, int64_t len) {
#if defined(__AVX512F__)
  if (len == NB) {  // the chunk in registers
    __m512 a0 = _mm512_loadu_ps(acc), a1 = _mm512_loadu_ps(acc + 16), a2 = _mm512_loadu_ps(acc + 32),
           a3 = _mm512_loadu_ps(acc + 48), a4 = _mm512_loadu_ps(acc + 64), a5 = _mm512_loadu_ps(acc + 80),
           a6 = _mm512_loadu_ps(acc + 96), a7 = _mm512_loadu_ps(acc + 112);
    for (int64_t q = 0; q < k; ++q) {
      const float* P = PT + idx[q] * N + n0;
      const __m512 w = _mm512_set1_ps(coef[q]);
      a0 = _mm512_fmadd_ps(w, _mm512_loadu_ps(P), a0);
      a1 = _mm512_fmadd_ps(w, _mm512_loadu_ps(P + 16), a1);
      a2 = _mm512_fmadd_ps(w, _mm512_loadu_ps(P + 32), a2);
      a3 = _mm512_fmadd_ps(w, _mm512_loadu_ps(P + 48), a3);
      a4 = _mm512_fmadd_ps(w, _mm512_loadu_ps(P + 64), a4);
      a5 = _mm512_fmadd_ps(w, _mm512_loadu_ps(P + 80), a5);
      a6 = _mm512_fmadd_ps(w, _mm512_loadu_ps(P + 96), a6);
      a7 = _mm512_fmadd_ps(w, _mm512_loadu_ps(P + 112), a7);
    }
    _mm512_storeu_ps(acc, a0); _mm512_storeu_ps(acc + 16, a1); _mm512_storeu_ps(acc + 32, a2);
    _mm512_storeu_ps(acc + 48, a3); _mm512_storeu_ps(acc + 64, a4); _mm512_storeu_ps(acc + 80, a5);
    _mm512_storeu_ps(acc + 96, a6); _mm512_storeu_ps(acc + 112, a7);
    return;
  }
#endif
  for (int64_t q = 0; q < k; ++q) {  // the same order and the same correctly rounded fma
    const float* P = PT + idx[q] * N + n0;
    const float w = coef[q];
    #pragma omp simd
    for (int64_t i = 0; i < len; ++i) acc[i] = std::fma(w, P[i], acc[i]);
  }
}

static inline void push_pull_columns(const float* acc, float* J, float* V, float* U, float* E, int64_t len,
                                     float a, float t) {
  #pragma omp simd
  for (int64_t i = 0; i < len; ++i) {
    const float j = acc[i];
    const float v = std::fma(a, j - V[i], V[i]);
    const float u = std::fma(a, j - U[i], U[i]);
    const float zp = v >= t ? 1.f : 0.f;
    const float zn = u <= -t ? 1.f : 0.f;
    J[i] = j;
    V[i] = v - v * zp;
    U[i] = u - u * zn;
    E[i] = zp - zn;
  }
}

void error_layer_sparse_(torch::Tensor j, torch::Tensor v_pos, torch::Tensor v_neg_negated, torch::Tensor e,
                         torch::Tensor c, torch::Tensor phi_t, torch::Tensor pairs, torch::Tensor row_start,
                         double beta, double alpha, double gain, double lif_alpha, double v_th) {
  check_float_contiguous("error_layer_sparse_", {j, v_pos, v_neg_negated, e, c, phi_t});
  TORCH_CHECK(pairs.scalar_type() == at::kLong && row_start.scalar_type() == at::kLong &&
              pairs.is_contiguous() && row_start.is_contiguous(), "error_layer_sparse_: expected int64 pairs");
  const int64_t R = j.size(0), N = j.size(1), M = c.size(1), n_pairs = pairs.numel();
  TORCH_CHECK(c.size(0) == R && phi_t.size(0) == M && phi_t.size(1) == N && row_start.numel() == R,
              "error_layer_sparse_: inconsistent shapes");
  float *J = j.data_ptr<float>(), *V = v_pos.data_ptr<float>(), *U = v_neg_negated.data_ptr<float>();
  float* E = e.data_ptr<float>();
  const float *C = c.data_ptr<float>(), *PT = phi_t.data_ptr<float>();
  const int64_t *PR = pairs.data_ptr<int64_t>(), *RS = row_start.data_ptr<int64_t>();
  const float b = beta, al = alpha, g = gain, a = lif_alpha, t = v_th;
  const int64_t n_blocks = (R + RB - 1) / RB;
  at::parallel_for(0, n_blocks, 1, [&](int64_t b0, int64_t b1) {
    std::vector<int64_t> idx(RB * M), count(RB), cursor(RB), stop(RB);
    std::vector<float> coef(RB * M);
    alignas(64) float acc[NB];
    for (int64_t blk = b0; blk < b1; ++blk) {
      const int64_t r0 = blk * RB, nr = std::min(RB, R - r0);
      for (int64_t i = 0; i < nr; ++i) {   // the block's coding spikes and active inputs
        const int64_t r = r0 + i;
        int64_t k = 0;
        for (int64_t m = 0; m < M; ++m) {
          const float cm = C[r * M + m];
          if (cm != 0.f) { idx[i * M + k] = m; coef[i * M + k] = al * cm; ++k; }
        }
        count[i] = k;
        cursor[i] = RS[r];
        stop[i] = (r + 1 < R) ? RS[r + 1] : n_pairs;
      }
      for (int64_t n0 = 0; n0 < N; n0 += NB) {
        const int64_t len = std::min(NB, N - n0);
        for (int64_t i = 0; i < nr; ++i) {
          const int64_t r = r0 + i, base = r * N + n0;
          #pragma omp simd
          for (int64_t q = 0; q < len; ++q) acc[q] = b * J[base + q];
          spike_columns(acc, PT, N, idx.data() + i * M, coef.data() + i * M, count[i], n0, len);
          // active inputs of this row in these columns (pairs are sorted)
          while (cursor[i] < stop[i] && PR[cursor[i]] < base + len) { acc[PR[cursor[i]] - base] -= g; ++cursor[i]; }
          push_pull_columns(acc, J + base, V + base, U + base, E + base, len, a, t);
        }
      }
    }
  });
}
