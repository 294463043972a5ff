# The vtest-drone benchmark (SPEC section 3): virtual drone camera over OpenCV's vtest.avi,
# events emulated at 346x260, halved to the network's 173x130.
kind: vtest_drone
index: 0            # 0, 1 or 2 (frames 0-264, 265-529, 530-794)
cache_dir: null     # default: snn_cl.data.default_cache_dir()
downsample: 2
dt_us: 5000
