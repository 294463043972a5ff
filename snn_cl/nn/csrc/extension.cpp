// The extension as one translation unit (what snn_cl/nn/backend.py compiles): the kernels are in
// files by what they do, each of which also compiles on its own, but the torch headers are most of
// a file's compile time: 3.4 min of CPU for the seven files apart, 1.2 min for this one (2026-12-17).
#include "push_pull.cpp"
#include "active_pairs.cpp"
#include "reductions.cpp"
#include "td_synapse.cpp"
#include "error_layer.cpp"
#include "stdp.cpp"
#include "readout.cpp"
#include "bindings.cpp"
