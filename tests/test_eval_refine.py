"""eval.refine: the attention refined with the events (an option beyond the paper)."""

from __future__ import annotations

import numpy as np
import pytest

from snn_cl.eval.refine import refine_maps


def test_events_refinement_keeps_only_attention_where_events_are_and_spans_zero_to_one():
    attention = np.zeros((2, 4, 5), np.float32)
    density = np.zeros((2, 4, 5), np.float32)
    attention[0, 1, 1], attention[0, 2, 3] = 2.0, 4.0  # two blobs of attention ...
    density[0, 2, 3], density[0, 3, 4] = 0.5, 1.0  # ... events under one of them and elsewhere
    attention[1] = -1.0  # negative attention is no attention
    density[1] = 1.0
    out = refine_maps(attention, density, "events")
    assert out[0, 1, 1] == 0.0 and out[0, 3, 4] == 0.0  # attention without events, events without attention
    assert out[0, 2, 3] == 1.0 and out.max() == 1.0  # both: the frame's maximum, renormalised to 1
    assert np.all(out[1] == 0.0)
    np.testing.assert_array_equal(refine_maps(attention, density, "none"), attention)


def test_bad_refinements_are_refused():
    with pytest.raises(ValueError, match="refine"):
        refine_maps(np.zeros((1, 2, 2)), np.zeros((1, 2, 2)), "gated")
    with pytest.raises(ValueError, match="differ"):
        refine_maps(np.zeros((1, 2, 2)), np.zeros((1, 2, 3)), "events")
