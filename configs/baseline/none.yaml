# The detector under test is the SNN itself (the paper's continual learner): no CNN baseline.
# The CNN contrast of the paper's Fig. comparefin: baseline=cnn_rgb or baseline=cnn_dvs (docs/baselines.md).
defaults:
  - schema
  - _self_
cnn: false
