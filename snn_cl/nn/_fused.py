"""C++ kernels of the SNN (one extension, built on first use and cached by torch).

Two kinds, kept apart because they promise different things:

* ``lif_pp_fused_`` — the error layer's push-pull update in one pass over the ``P x N`` pairs instead
  of six eager kernels (2 ``lerp_``, 2 compares, 2 resets) plus the signed-spike subtraction:
  0.97 ms vs 2.53 ms per step at the paper size, 1 thread.  Its arithmetic is ATen's vectorised
  ``lerp`` (``fma(w, end - start, start)``), the same compare and the same ``v - v * z`` reset, so it
  is **bit-identical** to :func:`snn_cl.nn.functional.lif_pp_step_` (tested; ``std::fma`` is
  correctly rounded with or without hardware FMA, ``-march=native`` makes it the hardware
  instruction: without it the software fma made the kernel 10x slower).  ``ConvDLBP`` uses it by
  default (``fused=True``).
* the **spike-driven kernels** (``ConvDLBP(sparse_kernels=True)``, opt-in): the same sums as the
  BLAS / oneDNN calls they replace, but following the spikes and in a fixed order of their own, so
  the results agree with the default path to float32 rounding, not bit for bit (and are the same
  for any thread count).  ``error_layer_sparse_`` (eq. ``eerr``: ``J_e <- beta J_e + a sum_m c_m
  Phi[:, m] - g s`` over each patch's coding spikes, then the push-pull update, one pass),
  ``trace_stdp_sparse_`` (eq. ``stdppp``: both outer products of the trace rule, over the pre
  spikes and the post spikes, and the post-trace update, one pass), ``td_sparse_update`` (eqs.
  ``firstlololffff``, ``stdprew1``: over the active inputs and the TD spikes), ``readout_forward`` /
  ``readout_backward`` (the 12 x 12, one-output convolution of the readout, which oneDNN pads to 16
  output channels).

Built once with ``torch.utils.cpp_extension.load_inline`` (~40 s, a one-line notice on stderr;
cached afterwards in torch's extension directory, keyed by this CPU's instruction set).  If no
compiler is available :func:`load` returns None with a warning and everything runs on the eager
kernels.
"""
from __future__ import annotations

import logging
import os
import sys
import threading
import warnings

_SOURCE = r"""
#include <torch/extension.h>
#include <atomic>
#include <cmath>
#include <cstring>
#include <vector>
#include <ATen/Parallel.h>
#if defined(__AVX512F__)
#include <immintrin.h>
#endif

static void check_float_contiguous(const char* where, std::initializer_list<torch::Tensor> ts) {
  for (const auto& t : ts) {
    TORCH_CHECK(t.is_contiguous(), where, ": expected contiguous tensors");
    TORCH_CHECK(t.scalar_type() == at::kFloat, where, ": expected float32 tensors");
  }
}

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

// ------------------------------------------------------------------ exact: the input's active pairs
// Active inputs of a bool frame [B, C, H, W] as sorted flat pairs (b P + p) N + n, p = py Dy + px the
// patches at (d py, d px) of size l that hold the pixel, n = (c l + y - d py) l + x - d px: a counting
// sort by row.  Pixels are visited in increasing order and, inside one patch, n grows with the pixel
// index (channel, then row, then column), so each row's pairs come out sorted: the same integers as
// sorting them (the numpy path of ConvDLBP._active_pairs).  Returns (flat, row, n, row_start [B P]).
std::vector<torch::Tensor> active_pairs(torch::Tensor spikes, int64_t l, int64_t d, int64_t Dx, int64_t Dy) {
  TORCH_CHECK(spikes.scalar_type() == at::kBool && spikes.is_contiguous() && spikes.dim() == 4,
              "active_pairs: expected contiguous bool spikes [B, C, H, W]");
  const int64_t B = spikes.size(0), C = spikes.size(1), H = spikes.size(2), W = spikes.size(3);
  const int64_t P = Dx * Dy, N = C * l * l, R = B * P, total_px = B * C * H * W;
  const uint8_t* S = reinterpret_cast<const uint8_t*>(spikes.data_ptr<bool>());
  // the active pixels, in increasing order (eight bytes at a time: ~98 % of the frame is zeros)
  std::vector<int64_t> active;
  int64_t a = 0;
  for (; a + 8 <= total_px; a += 8) {
    uint64_t word;
    std::memcpy(&word, S + a, 8);
    if (word == 0) continue;
    for (int64_t k = 0; k < 8; ++k)
      if (S[a + k]) active.push_back(a + k);
  }
  for (; a < total_px; ++a)
    if (S[a]) active.push_back(a);
  // patches [lo, hi] along one axis that hold coordinate v
  auto span = [&](int64_t v, int64_t D, int64_t& lo, int64_t& hi) {
    lo = v >= l ? (v - l) / d + 1 : 0;
    hi = std::min(v / d, D - 1);
  };
  std::vector<int64_t> count(R + 1, 0);
  for (const int64_t px_index : active) {
    const int64_t x = px_index % W, rest = px_index / W, y = rest % H, b = rest / (H * C);
    int64_t py0, py1, px0, px1;
    span(y, Dx, py0, py1);
    span(x, Dy, px0, px1);
    for (int64_t py = py0; py <= py1; ++py)
      for (int64_t px = px0; px <= px1; ++px) ++count[b * P + py * Dy + px + 1];
  }
  for (int64_t r = 0; r < R; ++r) count[r + 1] += count[r];
  const int64_t total = count[R];
  auto flat = torch::empty({total}, torch::kLong), row = torch::empty({total}, torch::kLong),
       col = torch::empty({total}, torch::kLong), row_start = torch::empty({R}, torch::kLong);
  int64_t *F = flat.data_ptr<int64_t>(), *RW = row.data_ptr<int64_t>(), *CL = col.data_ptr<int64_t>();
  std::copy(count.begin(), count.end() - 1, row_start.data_ptr<int64_t>());
  for (const int64_t px_index : active) {
    const int64_t x = px_index % W, rest = px_index / W, y = rest % H, c = (rest / H) % C, b = rest / (H * C);
    int64_t py0, py1, px0, px1;
    span(y, Dx, py0, py1);
    span(x, Dy, px0, px1);
    for (int64_t py = py0; py <= py1; ++py)
      for (int64_t px = px0; px <= px1; ++px) {
        const int64_t r = b * P + py * Dy + px, n = (c * l + y - d * py) * l + x - d * px, pos = count[r]++;
        RW[pos] = r; CL[pos] = n; F[pos] = r * N + n;
      }
  }
  return {flat, row, col, row_start};
}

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

// Readout: a convolution with one output channel over a padded input x [B, C, Hp, Wp], w [1, C, K, K].
// Output (oh, ow) is computed on the input's row pitch ("wide" index q = oh * Wp + ow, Q of them;
// columns ow >= OW are not outputs), so each term (c, kh, kw) is one contiguous run
// x_c[q + kh * Wp + kw]: long vector loops over blocks of QB outputs.  Each output sums its terms in
// the order (c, kh, kw), then adds the bias.
constexpr int64_t QB = 128;

static torch::Tensor padded_copy(const torch::Tensor& t, int64_t rows, int64_t len, int64_t front, int64_t back) {
  // [rows, front zeros | len values | back zeros]
  auto out = torch::zeros({rows, front + len + back}, t.options());
  out.narrow(1, front, len).copy_(t.reshape({rows, len}));
  return out;
}

// acc[i] = sum over terms (c, kh, kw), in that order, of w[c, kh, kw] * src[c * stride + sign * (kh * Wp + kw) + i]
// for i < QB (QB = 128 = 8 vectors of 16): the readout's forward (sign +1) and input gradient (sign -1).
static inline void correlate_block(const float* src, int64_t stride, const float* w, int64_t C, int64_t K, int64_t Wp,
                                   int64_t sign, float* acc) {
#if defined(__AVX512F__)
  __m512 a0 = _mm512_setzero_ps(), a1 = a0, a2 = a0, a3 = a0, a4 = a0, a5 = a0, a6 = a0, a7 = a0;
  for (int64_t c = 0; c < C; ++c)
    for (int64_t kh = 0; kh < K; ++kh)
      for (int64_t kw = 0; kw < K; ++kw) {
        const __m512 wv = _mm512_set1_ps(w[(c * K + kh) * K + kw]);
        const float* x = src + c * stride + sign * (kh * Wp + kw);
        a0 = _mm512_fmadd_ps(wv, _mm512_loadu_ps(x), a0);
        a1 = _mm512_fmadd_ps(wv, _mm512_loadu_ps(x + 16), a1);
        a2 = _mm512_fmadd_ps(wv, _mm512_loadu_ps(x + 32), a2);
        a3 = _mm512_fmadd_ps(wv, _mm512_loadu_ps(x + 48), a3);
        a4 = _mm512_fmadd_ps(wv, _mm512_loadu_ps(x + 64), a4);
        a5 = _mm512_fmadd_ps(wv, _mm512_loadu_ps(x + 80), a5);
        a6 = _mm512_fmadd_ps(wv, _mm512_loadu_ps(x + 96), a6);
        a7 = _mm512_fmadd_ps(wv, _mm512_loadu_ps(x + 112), a7);
      }
  _mm512_storeu_ps(acc, a0); _mm512_storeu_ps(acc + 16, a1); _mm512_storeu_ps(acc + 32, a2);
  _mm512_storeu_ps(acc + 48, a3); _mm512_storeu_ps(acc + 64, a4); _mm512_storeu_ps(acc + 80, a5);
  _mm512_storeu_ps(acc + 96, a6); _mm512_storeu_ps(acc + 112, a7);
#else  // the same order and the same correctly rounded fma: the same bits, slower
  for (int64_t i = 0; i < QB; ++i) acc[i] = 0.f;
  for (int64_t c = 0; c < C; ++c)
    for (int64_t kh = 0; kh < K; ++kh)
      for (int64_t kw = 0; kw < K; ++kw) {
        const float wv = w[(c * K + kh) * K + kw];
        const float* x = src + c * stride + sign * (kh * Wp + kw);
        #pragma omp simd
        for (int64_t i = 0; i < QB; ++i) acc[i] = std::fma(wv, x[i], acc[i]);
      }
#endif
}

// part[k * 16 + i] = sum over streams b, then over q0 = 0, 16, ... < nq, of g_b[q0 + i] * x_b[q0 + i + k]
// for k < 4: 16 lane-wise partial sums of four weight gradients of the readout.
static inline void weight_partials(const float* g, int64_t gpitch, const float* x, int64_t xpitch, int64_t B,
                                   int64_t nq, float* part) {
#if defined(__AVX512F__)
  __m512 a0 = _mm512_setzero_ps(), a1 = a0, a2 = a0, a3 = a0;
  for (int64_t b = 0; b < B; ++b) {
    const float *gb = g + b * gpitch, *xb = x + b * xpitch;
    for (int64_t q0 = 0; q0 < nq; q0 += 16) {
      const __m512 gv = _mm512_loadu_ps(gb + q0);
      a0 = _mm512_fmadd_ps(gv, _mm512_loadu_ps(xb + q0), a0);
      a1 = _mm512_fmadd_ps(gv, _mm512_loadu_ps(xb + q0 + 1), a1);
      a2 = _mm512_fmadd_ps(gv, _mm512_loadu_ps(xb + q0 + 2), a2);
      a3 = _mm512_fmadd_ps(gv, _mm512_loadu_ps(xb + q0 + 3), a3);
    }
  }
  _mm512_storeu_ps(part, a0); _mm512_storeu_ps(part + 16, a1);
  _mm512_storeu_ps(part + 32, a2); _mm512_storeu_ps(part + 48, a3);
#else  // the same order and the same correctly rounded fma
  for (int64_t i = 0; i < 64; ++i) part[i] = 0.f;
  for (int64_t b = 0; b < B; ++b) {
    const float *gb = g + b * gpitch, *xb = x + b * xpitch;
    for (int64_t q0 = 0; q0 < nq; q0 += 16)
      for (int64_t k = 0; k < 4; ++k) {
        #pragma omp simd
        for (int64_t i = 0; i < 16; ++i) part[k * 16 + i] = std::fma(gb[q0 + i], xb[q0 + i + k], part[k * 16 + i]);
      }
  }
#endif
}

torch::Tensor readout_forward(torch::Tensor x, torch::Tensor w, torch::Tensor bias) {
  check_float_contiguous("readout_forward", {x, w, bias});
  const int64_t B = x.size(0), C = x.size(1), Hp = x.size(2), Wp = x.size(3), K = w.size(2);
  const int64_t OH = Hp - K + 1, OW = Wp - K + 1, Q = (OH - 1) * Wp + OW, L = Hp * Wp;
  const int64_t nblocks = (Q + QB - 1) / QB, stride = L + QB;
  auto xp = padded_copy(x, B * C, L, 0, QB);
  auto wide = torch::empty({B, nblocks * QB}, x.options());
  const float *X = xp.data_ptr<float>(), *Wt = w.data_ptr<float>();
  float* O = wide.data_ptr<float>();
  at::parallel_for(0, B * nblocks, 1, [&](int64_t t0, int64_t t1) {
    for (int64_t t = t0; t < t1; ++t) {
      const int64_t b = t / nblocks, q0 = (t - b * nblocks) * QB;
      // one term (c, kh, kw) at a time for the QB outputs of the block: w[c, kh, kw] * x_c[q + kh Wp + kw]
      correlate_block(X + b * C * stride + q0, stride, Wt, C, K, Wp, 1, O + b * nblocks * QB + q0);
    }
  });
  const float b0 = bias.data_ptr<float>()[0];
  auto out = torch::empty({B, 1, OH, OW}, x.options());
  float* Y = out.data_ptr<float>();
  for (int64_t b = 0; b < B; ++b)
    for (int64_t oh = 0; oh < OH; ++oh)
      for (int64_t ow = 0; ow < OW; ++ow) Y[(b * OH + oh) * OW + ow] = O[b * nblocks * QB + oh * Wp + ow] + b0;
  return out;
}

// Gradients of readout_forward: (d x, d w); d bias is the sum of grad_out (taken by the caller).
std::vector<torch::Tensor> readout_backward(torch::Tensor grad_out, torch::Tensor x, torch::Tensor w,
                                            bool need_x, bool need_w) {
  check_float_contiguous("readout_backward", {grad_out, x, w});
  const int64_t B = x.size(0), C = x.size(1), Hp = x.size(2), Wp = x.size(3), K = w.size(2);
  const int64_t OH = Hp - K + 1, OW = Wp - K + 1, Q = (OH - 1) * Wp + OW, L = Hp * Wp;
  const int64_t reach = (K - 1) * Wp + (K - 1);   // largest kh * Wp + kw
  // grad_out on the wide index (zeros in the non-output columns), with zeros around it
  const int64_t gpitch = reach + L + QB;
  auto gpad = torch::zeros({B, gpitch}, x.options());
  float* GP = gpad.data_ptr<float>();
  const float* G = grad_out.data_ptr<float>();
  for (int64_t b = 0; b < B; ++b)
    for (int64_t oh = 0; oh < OH; ++oh)
      for (int64_t ow = 0; ow < OW; ++ow) GP[b * gpitch + reach + oh * Wp + ow] = G[(b * OH + oh) * OW + ow];
  const float* Wt = w.data_ptr<float>();
  torch::Tensor gx, gw;
  if (need_x) {
    // gx_c[p] = sum_{kh, kw} w[c, kh, kw] g[p - kh * Wp - kw], in the order (kh, kw)
    gx = torch::empty_like(x);
    float* GX = gx.data_ptr<float>();
    const int64_t nblocks = (L + QB - 1) / QB;
    at::parallel_for(0, B * C, 1, [&](int64_t t0, int64_t t1) {
      for (int64_t t = t0; t < t1; ++t) {
        const int64_t b = t / C, c = t - b * C;
        for (int64_t blk = 0; blk < nblocks; ++blk) {
          const int64_t p0 = blk * QB, n = std::min(QB, L - p0);
          float acc[QB];
          // terms (kh, kw): w[c, kh, kw] * g[p - kh Wp - kw]
          correlate_block(GP + b * gpitch + reach + p0, 0, Wt + c * K * K, 1, K, Wp, -1, acc);
          std::copy(acc, acc + n, GX + t * L + p0);
        }
      }
    });
  }
  if (need_w) {
    // gw[c, kh, kw] = sum_q g[q] x_c[q + kh * Wp + kw]: 16 partial sums per weight, added in order
    gw = torch::empty_like(w);
    float* GW = gw.data_ptr<float>();
    auto xp = padded_copy(x, B * C, L, 0, QB);
    const float* X = xp.data_ptr<float>();
    const int64_t stride = L + QB, nq = (Q + 15) / 16 * 16;
    at::parallel_for(0, C * K, 1, [&](int64_t t0, int64_t t1) {
      std::vector<float> part((K + 3) / 4 * 4 * 16);
      for (int64_t t = t0; t < t1; ++t) {
        const int64_t c = t / K, kh = t - c * K;
        for (int64_t kw0 = 0; kw0 < K; kw0 += 4)   // four weights at a time (reads past K stay in the padding)
          weight_partials(GP + reach, gpitch, X + c * stride + kh * Wp + kw0, C * stride, B, nq, part.data() + kw0 * 16);
        for (int64_t kw = 0; kw < K; ++kw) {
          float total = 0.f;
          for (int64_t i = 0; i < 16; ++i) total += part[kw * 16 + i];
          GW[(c * K + kh) * K + kw] = total;
        }
      }
    });
  }
  return {gx, gw};
}
"""

_FUNCTIONS = ["lif_pp_fused_", "trace_step_", "active_pairs", "error_layer_sparse_", "trace_stdp_sparse_", "td_sparse_update", "readout_forward",
              "readout_backward"]
_MODULE = None
_FAILED = False
# one build at a time: prebuild()'s thread and a first kernel call must not compile twice
_LOCK = threading.Lock()


def kernel_isa() -> str:
    """The instruction set the kernels are built for: ``"native"`` (``-march=native``) or ``"avx2"``
    (``-march=native -mno-avx512f``: no AVX-512, as on AMD EPYC and older Intel CPUs).

    ``SNN_CL_KERNEL_ISA=native|avx2`` chooses; unset, ``ATEN_CPU_CAPABILITY=avx2`` (or ``default``),
    which makes torch's own kernels behave like an AVX2 machine's, builds ours without AVX-512 too,
    so that one variable reproduces an AVX2 machine on an AVX-512 one.
    """
    isa = os.environ.get("SNN_CL_KERNEL_ISA", "").strip().lower()
    if isa:
        if isa not in ("native", "avx2"):
            raise ValueError(f"SNN_CL_KERNEL_ISA: expected native or avx2, got {isa!r}")
        return isa
    return "avx2" if os.environ.get("ATEN_CPU_CAPABILITY", "").strip().lower() in ("avx2", "default") else "native"


def _build_tag() -> str:
    """A short hash of this CPU's model and instruction-set flags and of the torch installation.

    The kernels are built with ``-march=native`` (less AVX-512 for :func:`kernel_isa` ``"avx2"``,
    which is in the name too); naming the extension after the CPU keeps a torch
    extension cache shared between different machines (a network home, a container image) from
    loading a binary built for instructions this CPU lacks.  The torch installation's path is in
    the name too: torch writes its include paths into the build file, so two virtual environments
    sharing one name would rebuild the extension in turn (~30 s each time) and could replace the
    library under a running process.
    """
    import hashlib
    import platform

    import torch

    info = platform.machine() + platform.processor() + os.path.dirname(os.path.abspath(torch.__file__)) + kernel_isa()
    try:
        with open("/proc/cpuinfo") as f:
            info += "".join(line for line in f if line.startswith(("model name", "flags")))
    except OSError:
        pass
    return hashlib.sha1(info.encode()).hexdigest()[:10]


def prebuild() -> threading.Thread:
    """Start building (or loading) the extension in a background thread; returns the thread.

    The compiler runs as a subprocess, so the build overlaps with whatever the caller does next
    (the main job builds its first sequence meanwhile); the first :func:`load` waits for it.
    """
    thread = threading.Thread(target=load, name="snn_cl-kernel-build", daemon=True)
    thread.start()
    return thread


def load():
    """The compiled extension module (built on first call), or None if it cannot be built."""
    if _MODULE is not None or _FAILED:
        return _MODULE
    with _LOCK:
        return _load_locked()


def _load_locked():
    global _MODULE, _FAILED
    if _MODULE is not None or _FAILED:
        return _MODULE
    name = f"snn_cl_kernels_{_build_tag()}"
    # torch logs a CUDA_HOME line when the CUDA build of torch imports cpp_extension on a machine
    # without CUDA; it says nothing about these CPU kernels
    ext_log = logging.getLogger("torch.utils.cpp_extension")
    level = ext_log.level
    ext_log.setLevel(logging.ERROR)
    try:
        from torch.utils.cpp_extension import _get_build_directory, load_inline

        if not os.path.exists(os.path.join(_get_build_directory(name, False), f"{name}.so")):
            print("snn_cl.nn: building the C++ kernels (once per machine, ~40 s; cached by torch)",
                  file=sys.stderr, flush=True)
        # -fopenmp: at::parallel_for is OpenMP in torch's CPU build and runs serially without it (the
        # extension then shares torch's libgomp, already loaded under the same soname)
        _MODULE = load_inline(name, cpp_sources=_SOURCE, functions=_FUNCTIONS,
                              extra_cflags=["-O3", "-march=native", *(["-mno-avx512f"] if kernel_isa() == "avx2" else []),
                                            "-fopenmp", "-ffp-contract=off"],
                              extra_ldflags=["-fopenmp"], verbose=False)
    except Exception as exc:  # no compiler, no headers, ...: fall back to the eager kernels
        _FAILED = True
        warnings.warn(f"snn_cl.nn: the C++ kernels could not be built ({exc}); using the eager kernels",
                      RuntimeWarning)
    finally:
        ext_log.setLevel(level)
    return _MODULE
