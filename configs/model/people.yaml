# The network sized to the people (docs/model.md, "A network sized to the people"): the sizing rule
# of snn_cl.labels.scale applied to the tuning flights' oracle boxes (median 9.0 x 25.4 px of the
# 173 x 130 input) gives a person-wide coding kernel, three cells across a person and a readout
# field of a person's height. Every other value is the paper's (model=dlbp).
defaults:
  - dlbp
  - _self_
kernel_size: 10
stride: 3
readout_kernel: 5
