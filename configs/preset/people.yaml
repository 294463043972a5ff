# @package _global_
# The default: the paper's system with a network sized to the people (model=people), every mechanism
# of the paper kept, chosen on the tuning split (docs/lab/decisions.md, "A network sized to the people").
#   snn-cl-run                 # this preset
#   snn-cl-run preset=paper    # the paper's exact configuration
defaults:
  - override /model: people
  - override /learner: paper
  - override /eval: paper
