name: ssdlite
params: {}
tile: null
