# Convolutional DLBP network (Tables paramsdvstrain1 / paramsdvstrain2); input size comes from
# the data after downsampling (130x173 for DAVIS346-sized data).
kernel_size: 30
stride: 5
n_kernels: 64
eta1: 0.07
init_std: 0.01
lateral: exact          # exact: W~ = Phi^T Phi;  learned: W~ learned by STDP (eq. waytocompute)
lif:
  tau_mem: 0.07
  v_th: 0.15
psc:
  tau_syn: 0.01
stdp:
  enabled: true
  mode: trace           # trace (eq. stdppp) or rate (eq. approx)
  negative: false       # true: negative STDP (amplitudes A/100, eq. negativeopt)
  strength: 1.0
  a_plus: 1.0
  a_minus: 0.8
  tau_plus: 0.02
  tau_minus: 0.008
  eta: 0.05
  weight_decay: 0.002
