# The continual learner (sections supervisi, wherethresh, antistd; docs/model.md "Continual learner"):
# the paper's rules at the paper's strengths, every value the schema's default (the fields of
# snn_cl.learn.LearnerConfig, documented there; snn-cl-run --cfg job lists them), so this file states
# nothing. An option of your own states only what it changes, e.g. lambda_u: 0.1.
defaults:
  - schema
  - _self_
