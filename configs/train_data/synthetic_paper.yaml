# The CNN's offline training set from elsewhere: the three 120-s synthetic indoor scenes of
# data=synthetic_paper (one walker each, exact boxes). Fold i's CNN trains on scene i (this data's
# fold-i learning sequence) and is tested on the run's fold i (docs/baselines.md, "Trained elsewhere"):
#   snn-cl-run baseline=cnn_dvs train_data=synthetic_paper baseline.epochs=4
# (2,400 frames a scene: 4 epochs make about the gradient steps of 30 over a 265-frame vtest-drone
# learning sequence). The values repeat data=synthetic_paper's: that config also sets the run's
# oracle, which a training set must not.
defaults:
  - /data/synthetic_schema@data
  - /oracle@oracle: ground_truth
  - _self_
data:
  kind: synthetic
  sequences: [0, 1, 2]          # scene seeds
  folds: [[0, 1], [1, 2], [2, 0]]
  downsample: 2
  dt_us: 5000
  duration_s: 120.0
  n_people: 1
  cache_dir: null
