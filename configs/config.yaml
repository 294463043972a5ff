# Main job of snn_cl (snn-cl-run): stream a DVS sequence through the convolutional SNN-STDP
# network (Fig. fig1) with on-line STDP, log to TensorBoard, checkpoint, and write a summary.
# Sweep from the shell, e.g.  snn-cl-run -m model.stdp.mode=trace,rate data=synthetic
defaults:
  - data: vtest_drone
  - model: dlbp
  - _self_

seed: 0
threads: null           # torch CPU threads (null: torch's default); 1 is faster on a busy machine
max_steps: null          # null = the whole sequence
progress: true
log_every: 50            # steps between TensorBoard scalars
image_every: 1000        # steps between TensorBoard images (events, coding activity, atoms)
checkpoint_every: 1000   # steps between atomic checkpoints (resume with resume=true in the same run dir)
resume: true             # continue from checkpoint.pt when the run dir holds one
tensorboard: true

hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
