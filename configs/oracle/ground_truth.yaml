# The exact boxes a synthetic sequence carries.
defaults:
  - schema
  - _self_
name: ground-truth
params: {}
tile: null
