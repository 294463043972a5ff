# @package _global_
# The paper's comparison (SNN vs the CNNs trained offline on each fold's own learning sequence) with
# every fold's detector also run over the real DAVIS346 street clip (cars, no people): false alarms
# per frame of each detector and of the references at their peak thresholds on the test folds.
# Three seeds first (docs/lab/results.md).
#   snn-cl-run +experiment=false_alarms
#   snn-cl-run +experiment=false_alarms preset=paper baseline=none
defaults:
  - override /hydra/launcher: joblib
threads: 1
progress: false
tensorboard: false
negatives: davis346_street.aedat4
hydra:
  mode: MULTIRUN
  launcher:
    n_jobs: 1   # one single-threaded job at a time beside other work; -1: one per core
  sweep:
    dir: multirun/false_alarms
  sweeper:
    params:
      baseline: none,cnn_rgb,cnn_dvs
      seeds: "[0],[1],[2]"
