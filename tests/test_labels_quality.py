"""Oracle quality on real frames (issue 7): the default oracle against the hand-made vtest reference.

The scoring, reference and crop code is ``experiments/oracle_quality.py`` (imported as a module, so
the test measures exactly what the experiment reports); the reference is
``tests/data/vtest_person_centres.json`` (how it was made: ``tests/data/README.md``).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from experiments import oracle_quality as oq

# measured with `python experiments/oracle_quality.py` (docs/labels.md, "Oracle quality"): the
# default oracle (YOLOv3-tiny at 608, untiled) on the 9 reference frames, found / centres and
# hits / boxes; the margin lets an OpenCV build lose about two people or add about two false alarms
MEASURED = {"full": {"recall": 49 / 52, "precision": 48 / 55}, "crop": {"recall": 32 / 34, "precision": 33 / 38}}
MARGIN = 0.05


# ----------------------------------------------------------------------------- scoring
def test_score_boxes_counts_by_hand():
    centres = np.array([[10.0, 10.0], [30.0, 10.0], [50.0, 50.0], [90.0, 90.0]])
    boxes = np.array(
        [
            [0, 0, 40, 20, 0.9],  # holds centres 0 and 1: one hit, merged
            [5, 5, 15, 15, 0.8],  # holds centre 0 again: a hit (duplicates are not penalised)
            [45, 45, 50, 50, 0.7],  # centre 2 on its corner: edges count as inside
            [60, 0, 80, 20, 0.6],  # holds nothing: a false alarm
        ]
    )
    counts = oq.score_boxes(boxes, centres)
    assert counts == oq.Counts(centres=4, found=3, boxes=4, hits=3, merged=1)
    assert counts.recall == 3 / 4 and counts.precision == 3 / 4
    total = counts + oq.score_boxes(np.zeros((0, 5)), np.array([[1.0, 1.0]]))
    assert total == oq.Counts(centres=5, found=3, boxes=4, hits=3, merged=1)
    assert np.isnan(oq.score_boxes(np.zeros((0, 5)), np.zeros((0, 2))).precision)


def test_score_boxes_refuses_a_bad_box_array():
    with pytest.raises(ValueError, match=r"boxes must be \[k, 4\] or \[k, 5\]"):
        oq.score_boxes(np.zeros((3, 3)), np.zeros((1, 2)))


def test_centres_in_crop_maps_and_drops_by_hand():
    # window x0=100, y0=50, 200x100 source px, resized to 400x200: scale 2
    centres = np.array([[100.0, 50.0], [150.0, 100.0], [299.0, 149.0], [300.0, 100.0], [99.0, 60.0]])
    mapped = oq.centres_in_crop(centres, (100.0, 50.0, 200.0, 100.0), (400, 200))
    np.testing.assert_allclose(mapped, [[0.0, 0.0], [100.0, 100.0], [398.0, 198.0]])


# ----------------------------------------------------------------------------- reference
def test_reference_file_is_well_formed():
    reference = oq.load_reference()
    doc = json.loads(oq.REFERENCE_PATH.read_text())
    assert len(reference) >= 6
    assert [r.frame for r in reference] == sorted(r.frame for r in reference)
    assert all(len(r.centres) >= 1 for r in reference)
    for entry in doc["frames"]:
        assert len(entry["heights_px"]) == len(entry["centres"])
        assert all(0 <= int(k) < len(entry["centres"]) for k in entry.get("notes", {}))
    # spread over the clip: every vtest-drone sequence holds reference frames
    assert set(oq.benchmark_crop_windows([r.frame for r in reference])) == {r.frame for r in reference}


def test_load_reference_refuses_centres_outside_the_frame(tmp_path):
    bad = tmp_path / "ref.json"
    bad.write_text(json.dumps({"frame_size": [768, 576], "frames": [{"frame": 3, "centres": [[10, 10], [800, 20]]}]}))
    with pytest.raises(ValueError, match=r"ref\.json: frame 3 has centres outside the 768x576 frame"):
        oq.load_reference(bad)
    bad.write_text(json.dumps({"frames": [{"frame": -1, "centres": []}]}))
    with pytest.raises(ValueError, match="integer 'frame' >= 0"):
        oq.load_reference(bad)


# ----------------------------------------------------------------------------- drone crops
def test_crop_windows_reproduce_the_builder(vtest_path):
    from snn_cl.data.trajectory import crop_window
    from snn_cl.data.vtest_drone import VtestDroneParams, build_vtest_drone_sequence

    params = VtestDroneParams(sensor_width=173, sensor_height=130, upsample_factor=2)
    sequence = build_vtest_drone_sequence((98, 102), seed=5, params=params, video=vtest_path, progress=False)
    windows, rgb_size = oq.drone_crop_windows((98, 102), 5, params, oq.video_fps(vtest_path))
    np.testing.assert_array_equal(windows, sequence.metadata["frame_windows_source_px"])
    assert list(rgb_size) == sequence.metadata["rgb_size"]
    frames = oq.read_frames(vtest_path, range(98, 102))
    for k in range(4):
        np.testing.assert_array_equal(
            crop_window(frames[98 + k], windows[k], rgb_size, antialias=params.antialias), sequence.frames[k]
        )


# ----------------------------------------------------------------------------- the default oracle
@pytest.fixture(scope="module")
def reference_views(vtest_path):
    from snn_cl.data.vtest_drone import VtestDroneParams

    reference = oq.load_reference()
    frames = oq.read_frames(vtest_path, [r.frame for r in reference])
    params = VtestDroneParams()
    crops = oq.benchmark_crop_windows([r.frame for r in reference], params, oq.video_fps(vtest_path))
    return oq.reference_views(reference, frames, crops, antialias=params.antialias)


def test_default_oracle_reaches_the_measured_recall_and_precision(reference_views, one_thread):
    import cv2

    from snn_cl.labels.registry import default_oracle

    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        scores = oq.score_oracle(default_oracle(), reference_views)
    finally:
        cv2.setNumThreads(threads)
    for view, measured in MEASURED.items():
        counts = scores[view].counts
        assert counts.recall >= measured["recall"] - MARGIN, (view, counts)
        assert counts.precision >= measured["precision"] - MARGIN, (view, counts)
