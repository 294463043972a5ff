# @package _global_
# The paper's gamma experiment (Fig. choosegamma): the focal loss's gamma in {0, 0.25, 0.5, 1, 2} at
# lambda_u = 0, lambda_s = 1, five seeds x three folds each.  Run: snn-cl-run +experiment=gamma
# (two single-threaded jobs at once); then: python experiments/paper_figures.py gamma multirun/gamma
# The sweep folder is fixed, so a rerun (another session) reuses every finished (seed, fold).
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
    dir: multirun/gamma
  sweeper:
    params:
      learner.gamma: 0,0.25,0.5,1,2
      learner.lambda_u: 0.0
      learner.lambda_s: 1.0
      seeds: "[0],[1],[2],[3],[4]"
