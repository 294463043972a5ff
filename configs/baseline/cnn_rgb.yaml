# The paper's "CNN-RGB" (sec. expres, Fig. comparefin): a ~500 KB SqueezeNet-style CenterNet trained
# offline on each fold's learning-sequence RGB frames (warped to the SNN's input size) and oracle boxes
# (docs/baselines.md); its training values are the schema's defaults (snn_cl.baselines.BaselineConfig).
defaults:
  - schema
  - _self_
cnn: true
