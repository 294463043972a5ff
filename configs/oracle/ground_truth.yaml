# The exact boxes a synthetic sequence carries.
name: ground-truth
params: {}
tile: null
