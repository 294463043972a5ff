"""snn_cl._atomic: a result file is replaced in one step or left as it was."""

from __future__ import annotations

import json

import pytest

from snn_cl._atomic import write_json


def test_write_json_round_trips_and_leaves_no_sibling(tmp_path):
    out = write_json(tmp_path / "r.json", {"peak_f1": [0.5, 0.25], "seed": 3})
    assert json.loads(out.read_text()) == {"peak_f1": [0.5, 0.25], "seed": 3}
    assert out.read_text().endswith("\n") and [p.name for p in tmp_path.iterdir()] == ["r.json"]


def test_a_document_that_cannot_be_written_leaves_the_old_file(tmp_path):
    out = write_json(tmp_path / "r.json", {"old": 1})
    with pytest.raises(TypeError):
        write_json(out, {"new": object()})  # not JSON: nothing is replaced, no half-written file
    assert json.loads(out.read_text()) == {"old": 1} and [p.name for p in tmp_path.iterdir()] == ["r.json"]
