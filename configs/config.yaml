# Main job of snn_cl (snn-cl-run): the paper's learn-on-one / test-on-another protocol (section expres).
# Each fold learns once over one sequence with on-line oracle labels, then tests on another; the SNN's
# attention maps and the event-density reference are scored by threshold + DBSCAN (peak F1).
#   snn-cl-run                                   # 3 folds on vtest-drone, paper defaults
#   snn-cl-run data=synthetic                    # procedural scenes with exact boxes, no downloads
#   snn-cl-run data=vtest_drone_long             # ~2-min learning sequences (5 flights per third), the paper's length
#   snn-cl-run baseline=cnn_dvs                  # the paper's CNN on DVS frames, trained offline per fold
#   snn-cl-run -m learner.gamma=0,0.5,1,2        # a Hydra multirun sweep (one folder per run)
#   snn-cl-run -m hydra/launcher=joblib learner.lambda_u=0,0.2 learner.lambda_s=1,0.8   # parallel
defaults:
  - config_schema   # the structured schema (snn_cl/config.py): a misspelt key is refused
  - oracle: yolov3_tiny   # before data: data=synthetic overrides it with ground_truth
  - data: vtest_drone
  - model: dlbp
  - learner: paper
  - eval: paper
  - baseline: none        # the SNN; baseline=cnn_rgb / cnn_dvs: the paper's offline CNN contrast
  - _self_

seeds: [0]               # learner seeds: a list, or a count n for 0..n-1 (10 seeds: ~10x the learning time)
threads: null            # torch CPU threads (null: chosen from the machine's load, snn_cl.runtime)
prepare_workers: 3       # vtest-drone: processes that build and label the sequences at once (1: lazily, in turn)
max_steps: null          # per sequence (null = whole sequences); for quick checks
progress: true
log_every: 50            # steps between TensorBoard scalars
image_every: 1000        # steps between TensorBoard figures (attention with boxes, atoms)
checkpoint_every: 1000   # steps between atomic checkpoints; a rerun in the same run dir resumes
tensorboard: true

hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    # the log file is <name>.log; Hydra would name it after the module holding main (snn_cl/cli/run.py)
    name: app
    chdir: false
