// The readout's direct convolution and its gradients (opt-in, AttentionReadout(direct=True)).
#include "kernels.h"
#include <algorithm>
#include <cmath>
#include <vector>
#if defined(__AVX512F__)
#include <immintrin.h>
#endif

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
