name: hog
params: {}
tile: null
