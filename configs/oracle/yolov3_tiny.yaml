# The default on-line labeller: Darknet YOLOv3-tiny through OpenCV DNN (snn_cl.labels.make_oracle).
defaults:
  - schema
  - _self_
name: yolov3-tiny
params: {}
tile: null               # null, or e.g. {grid: [3, 3], overlap: 0.25}
