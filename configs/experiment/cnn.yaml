# @package _global_
# The SNN against the paper's offline CNN baselines on RGB and DVS frames (Fig. comparefin), ten seeds x
# three folds each, beside the event-density reference (docs/baselines.md).
# Run: snn-cl-run +experiment=cnn; then: python experiments/paper_figures.py cnn multirun/cnn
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
    dir: multirun/cnn
  sweeper:
    params:
      baseline: none,cnn_rgb,cnn_dvs
      seeds: "[0],[1],[2],[3],[4],[5],[6],[7],[8],[9]"
