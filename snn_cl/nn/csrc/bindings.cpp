// The Python module: the bindings load_inline generated for these functions (torch's error
// handling around each call), written out.
#include <torch/extension.h>

#include "kernels.h"

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.def("lif_pp_fused_", torch::wrap_pybind_function(lif_pp_fused_), "lif_pp_fused_");
  m.def("trace_step_", torch::wrap_pybind_function(trace_step_), "trace_step_");
  m.def("active_pairs", torch::wrap_pybind_function(active_pairs), "active_pairs");
  m.def("error_layer_sparse_", torch::wrap_pybind_function(error_layer_sparse_), "error_layer_sparse_");
  m.def("trace_stdp_sparse_", torch::wrap_pybind_function(trace_stdp_sparse_), "trace_stdp_sparse_");
  m.def("td_sparse_update", torch::wrap_pybind_function(td_sparse_update), "td_sparse_update");
  m.def("readout_forward", torch::wrap_pybind_function(readout_forward), "readout_forward");
  m.def("readout_backward", torch::wrap_pybind_function(readout_backward), "readout_backward");
}
