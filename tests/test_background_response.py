"""experiments/background_response.py: the attention on people's events against the background's,
computed by hand on tiny maps."""

from __future__ import annotations

import numpy as np


def _script():
    from experiments import background_response

    return background_response


def test_frame_figures_equal_the_hand_computed_means_and_ratios():
    H, W = 4, 6
    inside = np.zeros((2, H, W), bool)
    inside[:, :2, :2] = True  # one box: the top-left 2 x 2 pixels
    density = np.zeros((2, H, W), np.float32)
    density[:, 0, 0] = 1.0  # an event pixel in the box
    density[:, 3, 5] = 0.5  # and one on the background
    density[1, 3, 4] = 0.5  # frame 1: a second background event pixel (the pan)
    attention = np.full((2, H, W), 0.1, np.float32)
    attention[:, 0, 0] = 0.8
    attention[:, 3, 5] = 0.2
    attention[1, 3, 4] = 0.6
    f = _script().frame_figures(attention, density, inside, grid_density=2 * attention)
    np.testing.assert_allclose(f["person"], [0.8, 0.8])
    np.testing.assert_allclose(f["background"], [0.2, 0.4])
    np.testing.assert_allclose(f["quiet"], [0.1, 0.1])  # the map's floor off the events
    np.testing.assert_allclose(f["selectivity"], [4.0, 2.0], rtol=1e-6)
    np.testing.assert_allclose(f["density_selectivity"], [2.0, 2.0])
    np.testing.assert_allclose(f["grid_density_selectivity"], [4.0, 2.0], rtol=1e-6)  # scale-free
    np.testing.assert_allclose(f["background_event_share"], [1 / 20, 2 / 20])


def test_a_frame_without_person_events_has_no_selectivity_and_does_not_count():
    inside = np.zeros((1, 3, 3), bool)
    inside[0, 0, 0] = True
    density = np.zeros((1, 3, 3), np.float32)
    density[0, 2, 2] = 1.0  # events on the background only
    f = _script().frame_figures(np.ones((1, 3, 3), np.float32), density, inside)
    assert np.isnan(f["person"][0]) and np.isnan(f["selectivity"][0]) and f["background"][0] == 1.0


def _row(value: float) -> dict:
    return dict.fromkeys(_script().SUMMARY_KEYS, value)


def test_paired_difference_is_on_the_shared_seeds_only():
    script = _script()
    a = {0: _row(1.0), 1: _row(2.0), 5: _row(9.0)}
    b = {0: _row(1.5), 1: _row(3.0), 7: _row(0.0)}
    result = script.summarise(a, b, ("a", "b"))
    assert result["difference"]["seeds"] == [0, 1]
    assert np.isclose(result["difference"]["selectivity"]["mean"], 0.75)
    assert np.isclose(result["groups"]["a"]["selectivity"]["mean"], 4.0)


def test_groups_without_a_shared_seed_get_their_figures_and_no_difference():
    # e.g. a synthetic run against a vtest-drone run: other data, other seeds
    result = _script().summarise({1: _row(1.5)}, {4: _row(2.5)}, ("synthetic", "long"))
    assert result["difference"] == {"seeds": []}
    assert result["groups"]["long"]["selectivity"]["mean"] == 2.5
