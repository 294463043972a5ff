# Convolutional SNN-STDP network and readout (Tables paramsdvstrain1 / paramsdvstrain2); the input
# size comes from the data after downsampling (130x173 for DAVIS346-sized data).
defaults:
  - schema
  - _self_
person_size: null         # null: the sizes below; auto or [w, h] (network-input px): kernel, stride, readout kernel sized to the people (snn_cl.labels.scale; auto: each fold's learning sequence's median oracle box)
kernel_size: 30
stride: 5
n_kernels: 64
eta1: 0.07
init_std: 0.01
lif:
  tau_mem: 0.07
  v_th: 0.15
psc:
  tau_syn: 0.01
readout_kernel: 12
readout_input: rates     # rates (the paper: T*); rates_magnitude / rates_events: T* and one channel giving back the activity / event level eq. norm removes (beyond the paper)
window_steps: 20
fused: true              # fused C++ kernels (bit-identical to eager; built once per machine on first use)
sparse_kernels: true     # spike-driven kernels (the default; false: the BLAS / oneDNN products, the earlier default, slower, equal to float32 rounding)
readout_direct: false    # the readout's convolution by the direct C++ kernel, not oneDNN: the same bits under AVX-512 and AVX2
neuron: lif              # the neuron model of the coding and error layers and the TD pair, by its registered name (snn_cl.nn.neuron_models; lif: the paper's push-pull LIF)
