# @package _global_
# Sensor shift: the CNNs trained offline on the DAVIS346-calibrated emulator's events
# (train_data=vtest_drone) and tested on the same test flights emulated with the textbook thresholds
# (data.emulator=textbook, ~1.8x the events), beside the SNN learning on the shifted events of each
# fold's learning sequence (what eq. norm is for: invariance to event density), and the CNNs fine-tuned
# on line over the shifted learning sequence (cnn_*_finetune). The RGB frames are the same under
# both emulators: CNN-RGB is the control. Three seeds first (docs/lab/results.md).
#   snn-cl-run +experiment=sensor_shift
#   snn-cl-run +experiment=sensor_shift preset=paper baseline=none
# Each job trains its own offline CNNs; to test one offline training in several settings (and
# fine-tune it) instead, give baseline.offline_from=<a finished CNN run> (docs/baselines.md).
defaults:
  - override /train_data: vtest_drone
  - override /hydra/launcher: joblib
threads: 1
progress: false
tensorboard: false
negatives: davis346_street.aedat4
data:
  emulator: textbook
hydra:
  mode: MULTIRUN
  launcher:
    n_jobs: 1   # one single-threaded job at a time beside other work; -1: one per core
  sweep:
    dir: multirun/sensor_shift
  sweeper:
    params:
      baseline: none,cnn_rgb,cnn_dvs,cnn_rgb_finetune,cnn_dvs_finetune
      seeds: "[0],[1],[2]"
