// The input's active (patch, offset) pairs, the index every layer's input sums follow.
#include "kernels.h"
#include <algorithm>
#include <cstring>
#include <vector>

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
