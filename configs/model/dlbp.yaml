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
  # Default: the paper's unsupervised term alone, negative STDP (amplitudes A/100, eq. negativeopt)
  # at lambda_u = 0.2 (eq. taskdriveq). Standard STDP alone (negative=false, strength=1) drifts at the
  # paper's scale on vtest-drone: Phi grows 3-7x and the coding layer saturates (docs/model.md).
  negative: true
  strength: 0.2
  a_plus: 1.0
  a_minus: 0.8
  tau_plus: 0.02
  tau_minus: 0.008
  eta: 0.05
  weight_decay: 0.002
