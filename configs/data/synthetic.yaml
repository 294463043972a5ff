# Procedural indoor scene with walking articulated people (exact boxes); no downloads.
kind: synthetic
duration_s: 4.0
n_people: 2
seed: 0
downsample: 2
dt_us: 5000
