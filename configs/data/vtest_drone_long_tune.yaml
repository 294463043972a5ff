# The tuning split's twin of data=vtest_drone_long: each third flown along the tuning trajectory
# (seeds 100-102) and four more (400s), joined into one ~2-min learning sequence, tested on the
# tuning split's standard-length sequences (data=vtest_drone_tune). Choices about long learning are
# made here; data=vtest_drone_long is only measured (docs/lab/decisions.md, "Tuning split").
defaults:
  - vtest_drone
  - _self_
sequences: [0, 1, 2, 0, 1, 2]
trajectory_seeds: [[100, 400, 401, 402, 403], [101, 410, 411, 412, 413], [102, 420, 421, 422, 423], 100, 101, 102]
folds: [[0, 4], [1, 5], [2, 3]]   # learn long j -> test tuning j+1
