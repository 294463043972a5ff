# @package _global_
# A CNN baseline trains offline on each fold's own learning sequence (the paper's comparison).
# train_data=vtest_drone / synthetic_paper: it trains on another data set instead (docs/baselines.md).
train_data: null
