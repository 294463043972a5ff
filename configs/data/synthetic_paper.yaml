# Procedural scenes at the paper's length: three 120-s scenes with one walking person each (the
# paper's f-wall acquisitions: ~2 min, one person walking in an indoor space), the paper's 3 folds
# (learn -> test as in vtest_drone); exact boxes. The first run renders the scenes into the sequence
# cache (~3 min of CPU and ~1.4 GB of memory per scene, docs/data.md); later runs read them back.
defaults:
  - synthetic
  - _self_
sequences: [0, 1, 2]          # scene seeds
folds: [[0, 1], [1, 2], [2, 0]]
duration_s: 120.0
n_people: 1
