"""eval.refine: the attention refined with the events, divided by each frame's maximum, or calibrated per
sequence on its running logit statistics (options beyond the paper)."""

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


def test_frame_max_refinement_scales_each_frame_to_its_peak_and_keeps_its_ranking():
    rng = np.random.default_rng(0)
    attention = rng.uniform(0.1, 1.0, (3, 4, 5)).astype(np.float32)
    attention[0, 0, 0] = -0.5  # negative attention is no attention
    attention[1] = 0.25 * attention[0]  # the same frame at a quarter of the scale ...
    attention[2] = 0.0  # ... and a frame with no attention at all
    out = refine_maps(attention, None, "frame_max")
    assert out.dtype == np.float32 and out[0].max() == pytest.approx(1.0)
    np.testing.assert_allclose(out[1], out[0], rtol=1e-6)  # the frame's scale is gone
    np.testing.assert_allclose(out[0], np.clip(attention[0], 0, None) / attention[0].max(), rtol=1e-6)
    assert out[0, 0, 0] == 0.0 and np.all(out[2] == 0.0)


def _logit(p):
    return np.log(p) - np.log1p(-p)


def test_sequence_logit_standardises_each_frame_by_the_running_statistics_of_the_frames_so_far():
    rng = np.random.default_rng(1)
    attention = rng.uniform(0.02, 0.98, (5, 3, 4))
    out = refine_maps(attention, None, "sequence_logit")
    assert out.dtype == np.float32 and out.shape == attention.shape
    for t in range(5):
        seen = _logit(attention[: t + 1])
        expected = 1 / (1 + np.exp(-(_logit(attention[t]) - seen.mean()) / seen.std()))
        np.testing.assert_allclose(out[t], expected, rtol=1e-5)
    # causal: what comes later changes nothing before it
    later = attention.copy()
    later[3:] = rng.uniform(0.9, 0.99, (2, 3, 4))
    np.testing.assert_array_equal(refine_maps(later, None, "sequence_logit")[:3], out[:3])
    # ranking within a frame is kept
    for t in range(5):
        np.testing.assert_array_equal(np.argsort(out[t], axis=None), np.argsort(attention[t], axis=None))


def test_sequence_logit_removes_an_acquisitions_affine_shift_of_the_logits():
    # the same maps from a readout whose logits are doubled and raised by 4 (an acquisition
    # with other event rates): after calibration both sequences are one, so one d_th suits both
    rng = np.random.default_rng(2)
    logits = rng.normal(-1.0, 1.0, (6, 4, 4))
    low = 1 / (1 + np.exp(-logits))
    high = 1 / (1 + np.exp(-(2.0 * logits + 4.0)))
    assert np.median(high) > 0.8 > 0.4 > np.median(low)
    np.testing.assert_allclose(
        refine_maps(high, None, "sequence_logit"), refine_maps(low, None, "sequence_logit"), atol=1e-5
    )
    # frame_max cannot do this: both sequences' frames peak near the same value
    assert np.abs(refine_maps(high, None, "frame_max") - refine_maps(low, None, "frame_max")).max() > 0.3


def test_bad_refinements_are_refused():
    with pytest.raises(ValueError, match="refine"):
        refine_maps(np.zeros((1, 2, 2)), np.zeros((1, 2, 2)), "gated")
    with pytest.raises(ValueError, match="differ"):
        refine_maps(np.zeros((1, 2, 2)), np.zeros((1, 2, 3)), "events")
    with pytest.raises(ValueError, match=r"sequence_logit.*\[0, 1\].*maximum of 3"):
        refine_maps(np.full((1, 2, 2), 3.0), None, "sequence_logit")


def test_reference_refinement_is_the_events_product_with_the_reference_and_needs_its_maps():
    rng = np.random.default_rng(1)
    attention = rng.uniform(0.0, 1.0, (2, 6, 7)).astype(np.float32)
    density = rng.uniform(0.0, 1.0, (2, 6, 7)).astype(np.float32)
    reference = rng.uniform(0.0, 1.0, (2, 6, 7)).astype(np.float32)
    out = refine_maps(attention, density, "reference", reference=reference)
    # the product is taken with the reference's maps, not with the naive density
    np.testing.assert_array_equal(out, refine_maps(attention, reference, "events"))
    assert not np.allclose(out, refine_maps(attention, density, "events"))
    # a map that says nothing (uniform) leaves the reference's ranking as it is
    flat = refine_maps(np.full_like(attention, 0.7), density, "reference", reference=reference)
    np.testing.assert_allclose(flat, reference / reference.reshape(2, -1).max(axis=1)[:, None, None], rtol=1e-6)
    with pytest.raises(ValueError, match="expected the reference's maps"):
        refine_maps(attention, density, "reference")
    with pytest.raises(ValueError, match="differ"):
        refine_maps(attention, density, "reference", reference=reference[:, :5])


def test_a_fold_refined_with_the_reference_uses_the_runs_reference_spec():
    from dataclasses import replace

    from snn_cl.eval import pr_curve
    from snn_cl.eval.references import reference_maps
    from snn_cl.eval.settings import EvalSettings
    from snn_cl.learn.protocol import refined_curve

    rng = np.random.default_rng(2)
    frames = 4
    density = rng.uniform(0.0, 1.0, (frames, 20, 24)).astype(np.float32)
    attention = rng.uniform(0.0, 1.0, (frames, 20, 24)).astype(np.float32)
    boxes = [np.array([[3.0, 2.0, 9.0, 16.0]])] * frames

    class Result:  # the fields of a TestResult that scoring reads
        pass

    result = Result()
    result.attention, result.density, result.boxes = attention, density, boxes
    settings = replace(EvalSettings(), refine="reference", reference="box:3x7")
    got = refined_curve(result, settings)
    maps = refine_maps(attention, density, "reference", reference=reference_maps(density, "box:3x7"))
    want = pr_curve(list(maps), boxes, **settings.pr_kwargs())
    np.testing.assert_array_equal(got.f1, want.f1)
