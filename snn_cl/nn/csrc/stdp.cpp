// The spike-driven trace STDP (opt-in, TraceSTDP on a module with sparse_kernels=True).
#include "kernels.h"
#include <algorithm>
#include <cmath>
#include <vector>
#if defined(__AVX512F__)
#include <immintrin.h>
#endif

// Trace STDP (eq. stdppp) over R rows sharing one weight [n_post, n_pre]:
//   dw[j, i] = a_plus sum_r post[r, j] x[r, i] - a_minus_g sum_r y[r, j] pre[r, i]   (y before this step)
// then y <- g_minus y + post, in the same pass.  Threads own blocks of JB post columns (their partial
// sums stay in L2) and take the rows r in order: each entry of dw sums its terms in row order whatever
// the number of threads.
constexpr int64_t JB = 64;

// one row r of a block of nj <= JB post columns: L[i][0:nj] += s_i y[0:nj] for the pre spikes,
// D[jj][0:A] += e[jj] x[0:A] for the post spikes, then y <- g y + e.
static inline void stdp_row(float* L, float* D, float* yr, const float* er, const float* xr, int64_t A,
                            const int64_t* col, const float* val, int64_t k, int64_t nj, float gm) {
#if defined(__AVX512F__)
  if (nj == JB) {
    const __m512 y0 = _mm512_loadu_ps(yr), y1 = _mm512_loadu_ps(yr + 16), y2 = _mm512_loadu_ps(yr + 32),
                 y3 = _mm512_loadu_ps(yr + 48);
    for (int64_t q = 0; q < k; ++q) {
      float* Lq = L + col[q] * JB;
      const __m512 s = _mm512_set1_ps(val[q]);
      _mm512_storeu_ps(Lq, _mm512_fmadd_ps(s, y0, _mm512_loadu_ps(Lq)));
      _mm512_storeu_ps(Lq + 16, _mm512_fmadd_ps(s, y1, _mm512_loadu_ps(Lq + 16)));
      _mm512_storeu_ps(Lq + 32, _mm512_fmadd_ps(s, y2, _mm512_loadu_ps(Lq + 32)));
      _mm512_storeu_ps(Lq + 48, _mm512_fmadd_ps(s, y3, _mm512_loadu_ps(Lq + 48)));
    }
    const __m512 zero = _mm512_setzero_ps(), g = _mm512_set1_ps(gm);
    const __m512 e[4] = {_mm512_loadu_ps(er), _mm512_loadu_ps(er + 16), _mm512_loadu_ps(er + 32),
                         _mm512_loadu_ps(er + 48)};
    for (int v = 0; v < 4; ++v) {
      for (__mmask16 m = _mm512_cmp_ps_mask(e[v], zero, _CMP_NEQ_UQ); m; m &= m - 1) {
        const int64_t jj = v * 16 + __builtin_ctz(m);
        const float ej = er[jj];
        float* Dj = D + jj * A;
        #pragma omp simd
        for (int64_t i = 0; i < A; ++i) Dj[i] = std::fma(ej, xr[i], Dj[i]);
      }
    }
    _mm512_storeu_ps(yr, _mm512_fmadd_ps(g, y0, e[0]));
    _mm512_storeu_ps(yr + 16, _mm512_fmadd_ps(g, y1, e[1]));
    _mm512_storeu_ps(yr + 32, _mm512_fmadd_ps(g, y2, e[2]));
    _mm512_storeu_ps(yr + 48, _mm512_fmadd_ps(g, y3, e[3]));
    return;
  }
#endif
  for (int64_t q = 0; q < k; ++q) {  // the same order and the same correctly rounded fma
    float* Lq = L + col[q] * JB;
    const float sq = val[q];
    #pragma omp simd
    for (int64_t jj = 0; jj < nj; ++jj) Lq[jj] = std::fma(sq, yr[jj], Lq[jj]);
  }
  for (int64_t jj = 0; jj < nj; ++jj) {
    const float ej = er[jj];
    if (ej != 0.f) {
      float* Dj = D + jj * A;
      #pragma omp simd
      for (int64_t i = 0; i < A; ++i) Dj[i] = std::fma(ej, xr[i], Dj[i]);
    }
  }
  #pragma omp simd
  for (int64_t jj = 0; jj < nj; ++jj) yr[jj] = std::fma(gm, yr[jj], er[jj]);
}

torch::Tensor trace_stdp_sparse_(torch::Tensor pre, torch::Tensor post, torch::Tensor x, torch::Tensor y,
                                 double a_plus, double a_minus_g, double g_minus) {
  check_float_contiguous("trace_stdp_sparse_", {pre, post, x, y});
  const int64_t R = pre.size(0), A = pre.size(1), Bn = post.size(1);
  TORCH_CHECK(post.size(0) == R && x.size(0) == R && x.size(1) == A && y.size(0) == R && y.size(1) == Bn,
              "trace_stdp_sparse_: inconsistent shapes");
  const float *PRE = pre.data_ptr<float>(), *POST = post.data_ptr<float>(), *X = x.data_ptr<float>();
  float* Y = y.data_ptr<float>();
  // the pre spikes, row by row (compressed rows)
  std::vector<int64_t> start(R + 1, 0), col;
  std::vector<float> val;
  for (int64_t r = 0; r < R; ++r) {
    for (int64_t i = 0; i < A; ++i) {
      const float s = PRE[r * A + i];
      if (s != 0.f) { col.push_back(i); val.push_back(s); }
    }
    start[r + 1] = col.size();
  }
  auto dw = torch::empty({Bn, A}, pre.options());
  float* DW = dw.data_ptr<float>();
  const float ap = a_plus, am = a_minus_g, gm = g_minus;
  const int64_t n_blocks = (Bn + JB - 1) / JB;
  at::parallel_for(0, n_blocks, 1, [&](int64_t b0, int64_t b1) {
    // this thread's blocks of columns; rows outer, so y and post stream through once, in order
    const int64_t nb = b1 - b0;
    std::vector<float> ltd(nb * A * JB, 0.f), ltp(nb * JB * A, 0.f);   // per block: [i][jj] and [jj][i]
    for (int64_t r = 0; r < R; ++r)
      for (int64_t blk = b0; blk < b1; ++blk) {
        const int64_t j0 = blk * JB, nj = std::min(JB, Bn - j0), o = (blk - b0) * A * JB;
        stdp_row(ltd.data() + o, ltp.data() + o, Y + r * Bn + j0, POST + r * Bn + j0, X + r * A, A,
                 col.data() + start[r], val.data() + start[r], start[r + 1] - start[r], nj, gm);
      }
    for (int64_t blk = b0; blk < b1; ++blk) {
      const int64_t j0 = blk * JB, nj = std::min(JB, Bn - j0), o = (blk - b0) * A * JB;
      for (int64_t jj = 0; jj < nj; ++jj)
        for (int64_t i = 0; i < A; ++i) DW[(j0 + jj) * A + i] = ap * ltp[o + jj * A + i] - am * ltd[o + i * JB + jj];
    }
  });
  return dw;
}
