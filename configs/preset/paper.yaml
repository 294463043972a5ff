# @package _global_
# The paper's exact configuration (Tables paramsdvstrain1 / paramsdvstrain2, sections postprocess and
# expres): the 30-px coding kernel at stride 5, the 12 x 12 readout, threshold + DBSCAN scoring.
#   snn-cl-run preset=paper
defaults:
  - override /model: dlbp
  - override /learner: paper
  - override /eval: paper
