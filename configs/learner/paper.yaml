# The continual learner (sections supervisi, wherethresh, antistd; docs/model.md "Continual learner").
defaults:
  - schema
  - _self_
lambda_u: 0.2            # unsupervised term (negative STDP, amplitudes A/100)
lambda_s: 0.8            # supervised TD term
unsupervised: negative   # negative (paper), positive (standard STDP), positive_a100 (standard STDP at A/100), none
stdp_mode: trace         # trace (eq. stdppp) or rate (eq. approx)
gamma: 0.5               # focal loss (Fig. choosegamma)
theta_th: 0.2            # TD pruning threshold on the weighted-mean loss
prune: step              # step: TD off for a step below theta_th (paper reading); entry: only the cells below it leave v
lr: 5.0e-06              # Adam, default betas
td_loss: sum             # sum: per-entry loss summed over the K outputs drives v; mean: weighted mean
v_gain: 1.0
readout_every: step      # step: every SNN step with the held label; label: once per label frame
scaler_momentum: null    # null: cumulative statistics (eq. norm2); a float in (0, 1): exponential
scaler_adapts_in_eval: false
label_geometry: receptive   # receptive (cells' receptive fields) or proportional (the paper's resize)
label_rule: every_box    # every_box: cells whose centre is in a box, and the nearest cells of a box holding none (border people); centre: the former only; core: every_box on each box's central part (centre-weighted, beyond the paper)
eta2: 0.05
weight_decay: 0.002      # lambda_2
decay_mode: step         # step: -eta2 lambda2 Phi every step (paper reading); none
a_plus: 1.0
a_minus: 0.8
tau_plus: 0.02
tau_minus: 0.008
freeze_phi: false        # readout-only ablation
