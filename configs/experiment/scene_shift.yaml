# @package _global_
# Scene shift: the CNNs trained offline elsewhere -- on the synthetic indoor scenes with exact boxes
# (train_data=synthetic_paper) -- and tested on the vtest-drone test sequences, beside the SNN learning
# on each fold's vtest-drone learning sequence as in the paper's protocol, and the CNNs also fine-tuned
# on line over that learning sequence (cnn_*_finetune); every fold's detector also counts its false
# alarms on the real DAVIS346 street clip (no people). Three seeds first (docs/lab/results.md).
#   snn-cl-run +experiment=scene_shift                                   # the default SNN and the four CNNs
#   snn-cl-run +experiment=scene_shift preset=paper baseline=none        # the paper's exact SNN
#   python experiments/shift_figures.py results/<folder>                 # every contender, SNN - CNN-DVS
# Each job trains its own offline CNNs; to test one offline training in several settings (and
# fine-tune it) instead, give baseline.offline_from=<a finished CNN run> (docs/baselines.md).
defaults:
  - override /train_data: synthetic_paper
  - override /hydra/launcher: joblib
threads: 1
progress: false
tensorboard: false
negatives: davis346_street.aedat4
baseline:
  epochs: 4   # 2,400 frames a scene x 4 epochs / 16 = 600 steps: about the 497 of 30 epochs over a 265-frame vtest-drone sequence
hydra:
  mode: MULTIRUN
  launcher:
    n_jobs: 1   # one single-threaded job at a time beside other work; -1: one per core
  sweep:
    dir: multirun/scene_shift
  sweeper:
    params:
      baseline: none,cnn_rgb,cnn_dvs,cnn_rgb_finetune,cnn_dvs_finetune
      seeds: "[0],[1],[2]"
