defaults:
  - schema
  - _self_
name: hog
params: {}
tile: null
