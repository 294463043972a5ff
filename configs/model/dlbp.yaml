# Convolutional SNN-STDP network and readout (Tables paramsdvstrain1 / paramsdvstrain2): the paper's
# sizes and constants, every one the schema's default (the fields of snn_cl.learn.LearnerConfig;
# snn-cl-run --cfg job lists them). The input size comes from the data after downsampling
# (130x173 for DAVIS346-sized data).
defaults:
  - schema
  - _self_
person_size: null         # null: the schema's sizes; auto or [w, h] (network-input px): kernel, stride, readout kernel sized to the people (snn_cl.labels.scale; auto: each fold's learning sequence's median oracle box)
