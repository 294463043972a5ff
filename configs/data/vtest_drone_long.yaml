# Longer learning, as the paper had (~2 min per learning sequence): each third of vtest.avi flown by
# the virtual drone five times, along five trajectories, one flight after another as ONE unshuffled
# learning sequence (5 x 26.4 s + 4 cuts of 0.1 s = 132.4 s, 26,481 steps at dt 5 ms); the first
# flight is the benchmark's own (seed j), so a long learning sequence starts as the standard one.
# The test sequences are the standard ones (third j, trajectory seed j), as in data=vtest_drone.
# It repeats footage: the same people walking the same street, seen from other viewpoints
# (docs/data.md, "Long learning sequences"). The first run builds and labels 12 new flights.
defaults:
  - vtest_drone
  - _self_
sequences: [0, 1, 2, 0, 1, 2]
# an entry that is a list: the flights over that third with these seeds, joined in order
trajectory_seeds: [[0, 300, 301, 302, 303], [1, 310, 311, 312, 313], [2, 320, 321, 322, 323], 0, 1, 2]
folds: [[0, 4], [1, 5], [2, 3]]   # the paper's 3 folds as in vtest_drone: learn long j -> test standard j+1
