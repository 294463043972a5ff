# The close-flight variant: the drone flies nearer (zoom 3-4 instead of 1.1-1.8), so people are about
# 2.4x larger (~22 x 60 px of the 173 x 130 input: as wide as the paper's 30-px coding kernel, like
# one walker in the paper's indoor frames) and fewer are in view; the view moves at about the same
# sensor speed (pan scaled by the mean zoom ratio).  The paper's configuration is measured here where
# it was designed to work (docs/data.md, "The close-flight variant").
defaults:
  - vtest_drone
  - _self_
zoom_range: [3.0, 4.0]
pan_speed_px_s: 7.0
