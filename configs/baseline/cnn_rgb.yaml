# The paper's "CNN-RGB" (sec. expres, Fig. comparefin): a ~500 KB SqueezeNet-style CenterNet trained
# offline on each fold's learning-sequence RGB frames and oracle boxes (docs/baselines.md).
defaults:
  - schema
  - _self_
cnn: true
modality: rgb            # rgb frames warped to the SNN's input size
epochs: 30               # fixed schedule, every epoch shuffled; no early stopping
batch_size: 16
lr: 2.0e-03              # Adam, cosine decay to 0
weight_decay: 1.0e-04
flip: true               # horizontal flips, probability 1/2
top_k: 20                # boxes decoded per frame (heatmap peaks)
min_score: 0.01          # boxes below are dropped; each kept box is filled with its score
