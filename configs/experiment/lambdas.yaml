# @package _global_
# The paper's lambda_u / lambda_s experiment: (lambda_u, lambda_s) in {(0, 1), (0.1, 0.9), (0.2, 0.8),
# (0.4, 0.6)} with negative STDP, five seeds x three folds each (the pairs are the lambdas group).
# Run: snn-cl-run +experiment=lambdas; then: python experiments/paper_figures.py lambdas multirun/lambdas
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
    dir: multirun/lambdas
  sweeper:
    params:
      +lambdas: u0_s1,u01_s09,u02_s08,u04_s06
      seeds: "[0],[1],[2],[3],[4]"
