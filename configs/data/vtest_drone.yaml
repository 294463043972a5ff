# The vtest-drone benchmark (SPEC section 3): a virtual drone camera over OpenCV's vtest.avi, events
# emulated at 346x260 (DAVIS346-calibrated emulator), halved to the network's 173x130.
defaults:
  - vtest_drone_schema
  - _self_
kind: vtest_drone
sequences: [0, 1, 2]          # frames 0-264, 265-529, 530-794
folds: [[0, 1], [1, 2], [2, 0]]   # the paper's 3 folds: learn -> test
downsample: 2
dt_us: 5000
trajectory_seeds: null        # null: the benchmark's drone trajectories (seeds 0, 1, 2); data=vtest_drone_tune flies others; an entry may be a list of seeds, flights joined into one sequence (data=vtest_drone_long)
zoom_range: [1.1, 1.8]        # the drone's zoom (1 = the widest view): people ~9 x 25 px of the 173 x 130 input
pan_speed_px_s: 17.0          # median speed of the view's centre, source pixels per second
emulator: davis346            # davis346 (calibrated preset) or textbook (the emulator's defaults)
cache_dir: null               # default: snn_cl.data.default_cache_dir()
