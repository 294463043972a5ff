# Any event recording snn_cl reads (aedat4, Prophesee raw/dat, hdf5, npz/npy, csv/txt):
#   snn-cl-run data=recording data.path=/path/to/file.aedat4
kind: recording
path: ???
downsample: 2
dt_us: 5000
sort: false         # sort events by time instead of refusing a file whose timestamps go back
