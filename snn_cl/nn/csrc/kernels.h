// The C++ kernels of snn_cl.nn: declarations shared by the sources and the bindings.
// Built by snn_cl/nn/backend.py (torch.utils.cpp_extension.load, -O3 -march=native -fopenmp
// -ffp-contract=off); docs/model.md, "Performance", says what each kernel promises.
#pragma once

#include <torch/types.h>
#include <ATen/Parallel.h>
#include <c10/util/Optional.h>
#include <cstdint>
#include <initializer_list>
#include <vector>

inline void check_float_contiguous(const char* where, std::initializer_list<torch::Tensor> ts) {
  for (const auto& t : ts) {
    TORCH_CHECK(t.is_contiguous(), where, ": expected contiguous tensors");
    TORCH_CHECK(t.scalar_type() == at::kFloat, where, ": expected float32 tensors");
  }
}

// bit-identical to the eager kernels (push_pull.cpp, td_synapse.cpp, active_pairs.cpp, reductions.cpp)
int64_t lif_pp_fused_(torch::Tensor j, torch::Tensor v_pos, torch::Tensor v_neg_negated, torch::Tensor e,
                      double alpha, double v_th, bool count_spikes);
void trace_step_(torch::Tensor s, torch::Tensor x, torch::Tensor y, c10::optional<torch::Tensor> z,
                 double g_plus, double g_minus, double a_plus, double a_minus);
std::vector<torch::Tensor> active_pairs(torch::Tensor spikes, int64_t l, int64_t d, int64_t Dx, int64_t Dy);
torch::Tensor welford_var(torch::Tensor x);
std::vector<torch::Tensor> spikes_by_column(torch::Tensor spikes, int64_t nnz);

// spike-driven, opt-in: equal to the default path to float32 rounding (error_layer.cpp, stdp.cpp,
// td_synapse.cpp, readout.cpp)
void error_layer_sparse_(torch::Tensor j, torch::Tensor v_pos, torch::Tensor v_neg_negated, torch::Tensor e,
                         torch::Tensor c, torch::Tensor phi_t, torch::Tensor pairs, torch::Tensor row_start,
                         double beta, double alpha, double gain, double lif_alpha, double v_th);
torch::Tensor trace_stdp_sparse_(torch::Tensor pre, torch::Tensor post, torch::Tensor x, torch::Tensor y,
                                 double a_plus, double a_minus_g, double g_minus);
torch::Tensor td_sparse_update(torch::Tensor pairs, torch::Tensor z_u, torch::Tensor u, torch::Tensor z_s,
                               int64_t Dy, int64_t l, int64_t d);
torch::Tensor readout_forward(torch::Tensor x, torch::Tensor w, torch::Tensor bias);
std::vector<torch::Tensor> readout_backward(torch::Tensor grad_out, torch::Tensor x, torch::Tensor w,
                                            bool need_x, bool need_w);
