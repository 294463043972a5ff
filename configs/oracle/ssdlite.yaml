defaults:
  - schema
  - _self_
name: ssdlite
params: {}
tile: null
