# Main job of snn_cl (snn-cl-run): the paper's learn-on-one / test-on-another protocol (section expres).
# Each fold learns once over one sequence with on-line oracle labels, then tests on another; the SNN's
# attention maps and the references that learn nothing are scored by threshold + DBSCAN (peak F1).
#   snn-cl-run                                   # 3 folds on vtest-drone, the network sized to the people
#   snn-cl-run preset=paper                      # the paper's exact configuration
#   snn-cl-run data=synthetic                    # procedural scenes with exact boxes, no downloads
#   snn-cl-run data=vtest_drone_long             # ~2-min learning sequences (5 flights per third), the paper's length
#   snn-cl-run baseline=cnn_dvs                  # the paper's CNN on DVS frames, trained offline per fold
#   snn-cl-run baseline=cnn_dvs train_data=synthetic_paper baseline.epochs=4   # ... trained elsewhere
#   snn-cl-run negatives=davis346_street.aedat4  # also false alarms per frame on a real street without people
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
  - train_data: none      # a CNN trains on each fold's learning sequence; train_data=vtest_drone / synthetic_paper: elsewhere
  - preset: people        # people: the network sized to the people (the default); paper: the paper's exact configuration
  - _self_

seeds: [0]               # learner seeds: a list, or a count n for 0..n-1 (10 seeds: ~10x the learning time)
threads: null            # torch CPU threads (null: chosen from the machine's load, snn_cl.runtime)
prepare_workers: 3       # vtest-drone: processes that build and label the sequences at once (1: lazily, in turn)
max_steps: null          # per sequence (null = whole sequences); for quick checks
progress: true           # progress bars (tqdm) while sequences are built, learned and tested
log_every: 50            # steps between TensorBoard scalars
image_every: 1000        # steps between TensorBoard figures (attention with boxes, atoms)
checkpoint_every: 1000   # steps between atomic checkpoints; a rerun in the same run dir resumes
tensorboard: true        # TensorBoard logs in <run>/tb (tensorboard --logdir outputs)
negatives: null          # a recording without people (path or asset name, e.g. davis346_street.aedat4): false alarms per frame of each fold's detector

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
  job_logging:
    # snn_cl logs through `logging`: the console shows the plain lines, app.log keeps them with time and source
    formatters:
      plain:
        format: '%(message)s'
    handlers:
      console:
        formatter: plain
  help:
    app_name: snn-cl-run
    header: |
      snn-cl-run: the main job of snn_cl. For each learner seed and fold, a fresh spiking network learns
      on the fly (STDP, negative STDP and a task-driven readout, labelled on line by an oracle) over one
      event sequence, is tested with learning off on another, and is scored (threshold + DBSCAN, peak F1)
      beside the event-density reference; means over seeds with 95 % intervals. Writes metrics.json,
      PR plots, montages, TensorBoard logs and checkpoints into the run folder (outputs/<date>/<time>).

      Usage: snn-cl-run [GROUP=OPTION ...] [KEY=VALUE ...]     one run
             snn-cl-run -m KEY=A,B ...                         a sweep, one folder per run (multirun/)
    footer: |
      Examples:
        snn-cl-run data=synthetic                          procedural scenes, exact boxes, no downloads
        snn-cl-run 'seeds=[0,1,2,3,4]' threads=1           five seeds: means with 95 % intervals
        snn-cl-run data=recording 'data.sequences=[a.aedat4,b.aedat4]'   your own recordings
        snn-cl-run -m hydra/launcher=joblib learner.lambda_u=0,0.2        a parallel sweep
        snn-cl-run +experiment=gamma                       a paper experiment
        snn-cl collect multirun/<date>/<time>              a sweep -> one table and PR plot
      Documentation: README.md and docs/ (the quickstart, the model, the API reference).
    template: |
      ${hydra.help.header}
      Config groups (GROUP=OPTION, * the default):
      ${snn_cl_help:groups}

      Run settings (KEY=VALUE; any key of the composed config, snn-cl-run --cfg job, is set the same way: learner.lambda_u=0.1):
      ${snn_cl_help:options}

      Flags (Hydra's; snn-cl-run --hydra-help lists all of them):
        --cfg job, -c job        print the composed config instead of running (--resolve: interpolations resolved)
        --multirun, -m           a sweep: every combination of the KEY=A,B values, one folder each (multirun/)
        --config-dir, -cd DIR    also search DIR for config options (your own data/NAME.yaml, model/NAME.yaml)
        --info, -i [WHAT]        Hydra's view of the config: all, config, defaults, defaults-tree, plugins, searchpath
        --shell-completion, -sc  install=bash (or fish): tab completion of groups and keys
        --version                the package's version (and torch's and Python's)
        --help, -h               this help; --hydra-help: Hydra's own

      ${hydra.help.footer}
  callbacks:
    # a multirun checks every point of its sweep before the first job starts (one bad point: no job)
    check_sweep:
      _target_: snn_cl.cli.sweep.CheckSweep
