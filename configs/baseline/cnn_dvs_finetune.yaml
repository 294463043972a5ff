# The CNN that also learns on the fly: CNN-DVS trained offline (on train_data, or on the fold's
# learning sequence), then fine-tuned on line over the fold's learning sequence in one unshuffled pass
# with the oracle's boxes, at the SNN's real-time budget (docs/baselines.md, "Fine-tuned on line").
#   snn-cl-run baseline=cnn_dvs_finetune train_data=synthetic_paper baseline.epochs=4
defaults:
  - cnn_dvs
  - _self_
finetune: true
