# The paper's "CNN-DVS" (sec. expres, Fig. comparefin): a ~500 KB SqueezeNet-style CenterNet trained
# offline on each fold's learning-sequence DVS frames (per-polarity event counts in the
# 33.3-ms window ending at each frame) and oracle boxes (docs/baselines.md); its training values are
# the schema's defaults (snn_cl.baselines.BaselineConfig).
defaults:
  - schema
  - _self_
cnn: true
modality: dvs            # per-polarity event counts, two channels
