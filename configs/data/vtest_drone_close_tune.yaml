# The close-flight variant's tuning split: the same close flights along other trajectories (seeds
# 100-102), for choices made on the close flights; the reported close folds are only measured.
defaults:
  - vtest_drone_close
  - _self_
trajectory_seeds: [100, 101, 102]
