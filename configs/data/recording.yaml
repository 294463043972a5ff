# Event recordings with RGB/APS frames (aedat4 with frames, or saved snn_cl sequence folders):
#   snn-cl-run data=recording 'data.sequences=[a.aedat4,b.aedat4]' 'data.folds=[[0,1],[1,0]]'
# Labels come from the oracle run on the recording's frames.
defaults:
  - recording_schema
  - _self_
kind: recording
sequences: ???
folds: [[0, 1]]
downsample: 2
dt_us: 5000
sort: false                   # sort events by time instead of refusing a file whose timestamps go back
