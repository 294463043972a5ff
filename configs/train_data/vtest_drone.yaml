# The CNN's offline training set from elsewhere: the vtest-drone benchmark's flights (the
# DAVIS346-calibrated emulator), labelled by YOLOv3-tiny. Fold i's CNN trains on this data's fold-i
# learning sequence and is tested on the run's fold i (docs/baselines.md, "Trained elsewhere"):
#   snn-cl-run data=synthetic_paper baseline=cnn_dvs train_data=vtest_drone     # scene shift
#   snn-cl-run data.emulator=textbook baseline=cnn_dvs train_data=vtest_drone   # sensor shift
defaults:
  - /data@data: vtest_drone
  - /oracle@oracle: yolov3_tiny
  - _self_
