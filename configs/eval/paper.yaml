# Post-processing and scoring (sections postprocess, expres): threshold + DBSCAN, the paper's values,
# every one the schema's default (the fields of snn_cl.eval.EvalSettings; snn-cl-run --cfg job lists
# them), with the no-learning references scored beside every map.
defaults:
  - schema
  - _self_
label_source: auto       # auto, oracle, ground_truth: the boxes learned from and scored against
