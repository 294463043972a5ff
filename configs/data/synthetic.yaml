# Procedural indoor scenes with walking articulated people and exact boxes; no downloads.
# Labels are the exact boxes (oracle: ground_truth).
defaults:
  - synthetic_schema
  - override /oracle@_global_.oracle: ground_truth
  - _self_
kind: synthetic
sequences: [0, 1]             # scene seeds
folds: [[0, 1]]
downsample: 2
dt_us: 5000
duration_s: 20.0
n_people: 2
cache_dir: null               # rendered scenes are cached; default: snn_cl.data.default_cache_dir()
