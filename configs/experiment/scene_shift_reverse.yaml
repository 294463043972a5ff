# @package _global_
# The reverse scene shift: the CNNs trained offline on the vtest-drone flights (train_data=vtest_drone,
# 30 epochs over each fold's 265-frame learning sequence) and tested on the synthetic indoor scenes of
# data=synthetic_paper (one walker each, ~2 min, exact boxes: the paper's own kind of acquisition),
# beside the SNN learning on each fold's synthetic learning scene, and the CNNs fine-tuned on line
# over that scene (cnn_*_finetune). Three seeds first (docs/lab/results.md).
#   snn-cl-run +experiment=scene_shift_reverse
#   snn-cl-run +experiment=scene_shift_reverse preset=paper baseline=none
# Each job trains its own offline CNNs; to test one offline training in several settings (and
# fine-tune it) instead, give baseline.offline_from=<a finished CNN run> (docs/baselines.md).
defaults:
  - override /data: synthetic_paper
  - override /train_data: vtest_drone
  - override /hydra/launcher: joblib
threads: 1
progress: false
tensorboard: false
hydra:
  mode: MULTIRUN
  launcher:
    n_jobs: 1   # one single-threaded job at a time beside other work; -1: one per core
  sweep:
    dir: multirun/scene_shift_reverse
  sweeper:
    params:
      baseline: none,cnn_rgb,cnn_dvs,cnn_rgb_finetune,cnn_dvs_finetune
      seeds: "[0],[1],[2]"
