# @package _global_
# Negative vs positive unsupervised STDP at (lambda_u, lambda_s) = (0.2, 0.8) (the paper: positive STDP
# gives more false alarms), five seeds x three folds each; positive_a100 is our control, standard STDP at
# the negative rule's amplitudes A/100, which changes the sign only (docs/model.md, "Sign conventions").
# Run: snn-cl-run +experiment=stdp_sign; then: python experiments/paper_figures.py stdp_sign multirun/stdp_sign
defaults:
  - override /preset: paper   # the paper's experiment, on the paper's configuration
  - override /hydra/launcher: joblib
threads: 1
progress: false
hydra:
  mode: MULTIRUN
  launcher:
    n_jobs: -1   # one single-threaded job per core (joblib: -1 = all): x1.48 the fold-runs/h of one 2-thread job on 2 cores (benchmarks/bench_sweep.py)
  sweep:
    dir: multirun/stdp_sign
  sweeper:
    params:
      learner.unsupervised: negative,positive,positive_a100
      learner.lambda_u: 0.2
      learner.lambda_s: 0.8
      seeds: "[0],[1],[2],[3],[4]"
