# Post-processing and scoring (sections postprocess, expres; SPEC section 4).
defaults:
  - schema
  - _self_
eps: 5.0
min_samples: 2
n_thresholds: 101        # d_th = linspace(0, 1, n)
match_method: centroid   # centroid (a cluster centroid inside the box) or iou
assignment: greedy       # greedy (by cluster score) or optimal (maximum bipartite matching)
refine: none             # none; events: also score the attention x the event density; frame_max: also score it divided by each frame's maximum; sequence_logit: also score it calibrated per test sequence on its running logit statistics; reference: also score it x the reference's map (all beyond the paper; the raw SNN stays the figure)
detector: dbscan         # dbscan (the paper: threshold + DBSCAN clusters) or peaks (local maxima >= peak_radius px apart, beyond the paper: neighbours stay two detections)
peak_radius: 4.0         # pixels, for detector=peaks
references: [density, "box:10", "gaussian:3", "box:5x18"]   # no-learning detectors scored beside every map (snn_cl.eval.references)
reference: "box:5x18"    # "the reference": the strongest no-learning detector on the tuning split under DBSCAN (docs/lab/decisions.md), paired differences against it
label_source: auto       # auto, oracle, ground_truth: the boxes learned from and scored against
