// The Python module (the bindings load_inline generated for these functions: torch's error handling
// around each call, written out), and the same kernels registered as torch operators
// (torch.ops.snn_cl.*) for torch.compile: a schema that says what each one mutates, and a CPU kernel
// that calls the function above it unchanged.  Their fake (meta) implementations, which give the
// shapes of the outputs without running anything, are in snn_cl/nn/custom_ops.py.
#include <torch/extension.h>
#include <torch/library.h>

#include "kernels.h"

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.def("lif_pp_fused_", torch::wrap_pybind_function(lif_pp_fused_), "lif_pp_fused_");
  m.def("trace_step_", torch::wrap_pybind_function(trace_step_), "trace_step_");
  m.def("active_pairs", torch::wrap_pybind_function(active_pairs), "active_pairs");
  m.def("welford_var", torch::wrap_pybind_function(welford_var), "welford_var");
  m.def("spikes_by_column", torch::wrap_pybind_function(spikes_by_column), "spikes_by_column");
  m.def("error_layer_sparse_", torch::wrap_pybind_function(error_layer_sparse_), "error_layer_sparse_");
  m.def("trace_stdp_sparse_", torch::wrap_pybind_function(trace_stdp_sparse_), "trace_stdp_sparse_");
  m.def("td_sparse_update", torch::wrap_pybind_function(td_sparse_update), "td_sparse_update");
  m.def("readout_forward", torch::wrap_pybind_function(readout_forward), "readout_forward");
  m.def("readout_backward", torch::wrap_pybind_function(readout_backward), "readout_backward");
}

// ------------------------------------------------------------------ operators (torch.ops.snn_cl)
// The operators' schemas differ from the functions' in two places only, as torch.compile needs:
// lif_pp_fused_ returns nothing (a mutating operator returns no number; the spike count is the
// eager layers' shortcut) and readout_backward returns two tensors, empty where not asked for.
namespace {

void lif_pp_fused_op(const at::Tensor& j, at::Tensor& v_pos, at::Tensor& v_neg_negated, at::Tensor& e, double alpha,
                     double v_th) {
  lif_pp_fused_(j, v_pos, v_neg_negated, e, alpha, v_th, false);
}

void trace_step_op(const at::Tensor& s, at::Tensor& x, at::Tensor& y, const c10::optional<at::Tensor>& z,
                   double g_plus, double g_minus, double a_plus, double a_minus) {
  trace_step_(s, x, y, z, g_plus, g_minus, a_plus, a_minus);
}

std::vector<at::Tensor> active_pairs_op(const at::Tensor& spikes, int64_t l, int64_t d, int64_t Dx, int64_t Dy) {
  return active_pairs(spikes, l, d, Dx, Dy);
}

at::Tensor welford_var_op(const at::Tensor& x) { return welford_var(x); }

std::vector<at::Tensor> spikes_by_column_op(const at::Tensor& spikes, int64_t nnz) { return spikes_by_column(spikes, nnz); }

void error_layer_sparse_op(at::Tensor& j, at::Tensor& v_pos, at::Tensor& v_neg_negated, at::Tensor& e,
                           const at::Tensor& c, const at::Tensor& phi_t, const at::Tensor& pairs,
                           const at::Tensor& row_start, double beta, double alpha, double gain, double lif_alpha,
                           double v_th) {
  error_layer_sparse_(j, v_pos, v_neg_negated, e, c, phi_t, pairs, row_start, beta, alpha, gain, lif_alpha, v_th);
}

at::Tensor trace_stdp_sparse_op(const at::Tensor& pre, const at::Tensor& post, const at::Tensor& x, at::Tensor& y,
                                double a_plus, double a_minus_g, double g_minus) {
  return trace_stdp_sparse_(pre, post, x, y, a_plus, a_minus_g, g_minus);
}

at::Tensor td_sparse_update_op(const at::Tensor& pairs, const at::Tensor& z_u, const at::Tensor& u,
                               const at::Tensor& z_s, int64_t Dy, int64_t l, int64_t d) {
  return td_sparse_update(pairs, z_u, u, z_s, Dy, l, d);
}

at::Tensor readout_forward_op(const at::Tensor& x, const at::Tensor& w, const at::Tensor& bias) {
  return readout_forward(x, w, bias);
}

std::tuple<at::Tensor, at::Tensor> readout_backward_op(const at::Tensor& grad_out, const at::Tensor& x,
                                                       const at::Tensor& w, bool need_x, bool need_w) {
  auto grads = readout_backward(grad_out, x, w, need_x, need_w);
  auto none = at::empty({0}, x.options());
  return {grads[0].defined() ? grads[0] : none, grads[1].defined() ? grads[1] : none};
}

}  // namespace

TORCH_LIBRARY(snn_cl, m) {
  m.def("lif_pp_fused_(Tensor j, Tensor(a!) v_pos, Tensor(b!) v_neg_negated, Tensor(c!) e, float alpha, "
        "float v_th) -> ()");
  m.def("trace_step_(Tensor s, Tensor(a!) x, Tensor(b!) y, Tensor(c!)? z, float g_plus, float g_minus, "
        "float a_plus, float a_minus) -> ()");
  m.def("active_pairs(Tensor spikes, int l, int d, int Dx, int Dy) -> Tensor[]");
  m.def("welford_var(Tensor x) -> Tensor");
  m.def("spikes_by_column(Tensor spikes, int nnz) -> Tensor[]");
  m.def("error_layer_sparse_(Tensor(a!) j, Tensor(b!) v_pos, Tensor(c!) v_neg_negated, Tensor(d!) e, Tensor c, "
        "Tensor phi_t, Tensor pairs, Tensor row_start, float beta, float alpha, float gain, float lif_alpha, "
        "float v_th) -> ()");
  m.def("trace_stdp_sparse_(Tensor pre, Tensor post, Tensor x, Tensor(a!) y, float a_plus, float a_minus_g, "
        "float g_minus) -> Tensor");
  m.def("td_sparse_update(Tensor pairs, Tensor z_u, Tensor u, Tensor z_s, int Dy, int l, int d) -> Tensor");
  m.def("readout_forward(Tensor x, Tensor w, Tensor bias) -> Tensor");
  m.def("readout_backward(Tensor grad_out, Tensor x, Tensor w, bool need_x, bool need_w) -> (Tensor, Tensor)");
}

TORCH_LIBRARY_IMPL(snn_cl, CPU, m) {
  m.impl("lif_pp_fused_", &lif_pp_fused_op);
  m.impl("trace_step_", &trace_step_op);
  m.impl("active_pairs", &active_pairs_op);
  m.impl("welford_var", &welford_var_op);
  m.impl("spikes_by_column", &spikes_by_column_op);
  m.impl("error_layer_sparse_", &error_layer_sparse_op);
  m.impl("trace_stdp_sparse_", &trace_stdp_sparse_op);
  m.impl("td_sparse_update", &td_sparse_update_op);
  m.impl("readout_forward", &readout_forward_op);
  m.impl("readout_backward", &readout_backward_op);
}
