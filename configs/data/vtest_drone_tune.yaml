# The tuning split: the vtest-drone sequences flown along other drone trajectories (seeds 100-102)
# over the same three thirds of vtest.avi. Defaults are chosen here; the reported folds
# (data=vtest_drone, trajectory seeds 0-2) are only measured (docs/lab/decisions.md, "Tuning split").
defaults:
  - vtest_drone
  - _self_
trajectory_seeds: [100, 101, 102]   # one per entry of sequences
