"""Label maps and their interpolation back to input pixels (section wherethresh), both geometries.

Small grid used by the hand-computed cases: input 40 x 50, l = 10, d = 5 -> D = 7 x 9.
Receptive centres: rows 5 i + 5 (5, 10, ..., 35), columns 5 j + 5 (5, ..., 45).
Proportional centres: rows (i + 1/2) 40/7 = 2.86, 8.57, 14.29, 20, 25.71, 31.43, 37.14;
columns (j + 1/2) 50/9 = 2.78, 8.33, 13.89, 19.44, 25, 30.56, 36.11, 41.67, 47.22.
"""

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from snn_cl.events import SensorSize
from snn_cl.labels import attention_to_input, boxes_without_cells, cell_centres, label_map, scale_boxes, through_grid

SMALL = dict(input_size=(40, 50), kernel_size=10, stride=5)


def _expected(rows, cols, shape=(7, 9)):
    """A map with ones at the given (row set x column set) blocks, written by hand in the cases below."""
    out = torch.zeros(shape)
    for r, c in zip(rows, cols):
        out[np.ix_(r, c)] = 1.0
    return out


@pytest.mark.parametrize(
    "geometry, boxes, rows, cols",
    [
        # box edges on cell centres: lower edges included, upper edges excluded (half-open)
        ("receptive", [[10, 10, 25, 20]], [[1, 2]], [[1, 2, 3]]),
        ("proportional", [[10, 10, 25, 20]], [[2]], [[2, 3]]),  # centres 20 (row 3) and 25 (col 4) excluded
        ("receptive", [[25, 20, 30, 21]], [[3]], [[4]]),  # y1 = 20, x1 = 25 are centres: included
        ("proportional", [[25, 20, 30, 21]], [[3]], [[4]]),  # the same centres exist in this geometry
        # smaller than a cell
        ("receptive", [[11, 11, 14, 14]], [], []),  # holds no centre
        ("receptive", [[14, 14, 16, 16]], [[2]], [[2]]),  # holds centre (15, 15)
        ("proportional", [[14, 14, 16, 16]], [], []),  # row 14.29 in, column 13.89 out
        # two boxes
        ("receptive", [[0, 0, 12, 12], [30, 25, 50, 40]], [[0, 1], [4, 5, 6]], [[0, 1], [5, 6, 7, 8]]),
        ("proportional", [[0, 0, 12, 12], [30, 25, 50, 40]], [[0, 1], [4, 5, 6]], [[0, 1], [5, 6, 7, 8]]),
        # partly and wholly outside the input
        ("receptive", [[-20, 30, 7, 100]], [[5, 6]], [[0]]),
        ("proportional", [[-20, 30, 7, 100]], [[5, 6]], [[0]]),
        ("receptive", [[60, 0, 80, 10]], [], []),
        # oracle boxes with a score column: the score is ignored
        ("receptive", [[14, 14, 16, 16, 0.3]], [[2]], [[2]]),
    ],
)
def test_label_map_equals_hand_computed_map(geometry, boxes, rows, cols):
    y = label_map(np.array(boxes, dtype=np.float64), geometry=geometry, **SMALL)
    assert y.dtype == torch.float32 and y.shape == (7, 9)
    assert torch.equal(y, _expected(rows, cols))


@pytest.mark.parametrize("empty", [[], np.zeros((0, 4)), np.zeros((0, 5)), torch.zeros(0, 4)])
def test_label_map_without_boxes_is_all_zero(empty):
    assert torch.equal(label_map(empty, **SMALL), torch.zeros(7, 9))


def test_paper_size_centres_and_geometry_offsets():
    rows, cols = cell_centres((130, 173))
    assert np.array_equal(rows, 5 * np.arange(21) + 15.0) and np.array_equal(cols, 5 * np.arange(29) + 15.0)
    p_rows, p_cols = cell_centres((130, 173), geometry="proportional")
    assert np.allclose(p_rows, 130 / 21 * np.arange(21) + 65 / 21) and np.isclose(
        p_rows[1] - p_rows[0], 6.19, atol=5e-3
    )
    # the two geometries disagree most at the borders: 11.9 px in rows, 15.0 px in columns (docs/lab/decisions.md)
    assert np.isclose(np.abs(rows - p_rows).max(), 11.905, atol=1e-3)
    assert np.isclose(np.abs(cols - p_cols).max(), 15.017, atol=1e-3)
    assert label_map([[0, 0, 173, 130]]).shape == (21, 29)


def test_receptive_upsampling_matches_grid_sample_and_hand_values():
    g = torch.Generator().manual_seed(0)
    a = torch.rand(2, 3, 7, 9, generator=g, dtype=torch.float64)
    up = attention_to_input(a, geometry="receptive", **SMALL)
    assert up.shape == (2, 3, 40, 50) and up.dtype == torch.float64
    # hand values: pixel row 14 (centre 14.5) lies 0.9 of the way from centre 10 (cell 1) to 15 (cell 2);
    # pixel row 0 (centre 0.5) is before the first centre 5: constant
    # and pixel column 24 (centre 24.5) 0.9 of the way from centre 20 (cell 3) to 25 (cell 4)
    expected = 0.01 * a[..., 1, 3] + 0.09 * a[..., 1, 4] + 0.09 * a[..., 2, 3] + 0.81 * a[..., 2, 4]
    assert torch.allclose(up[..., 14, 24], expected, rtol=1e-12, atol=0)
    assert torch.allclose(up[..., 0, 0], a[..., 0, 0])
    assert torch.allclose(up[..., 39, 49], a[..., 6, 8])
    # independent reference: bilinear grid_sample at the pixel centres mapped to cell coordinates, border-clamped
    ys = (torch.arange(40, dtype=torch.float64) + 0.5 - 5) / 5 / 6 * 2 - 1
    xs = (torch.arange(50, dtype=torch.float64) + 0.5 - 5) / 5 / 8 * 2 - 1
    grid = torch.stack(torch.meshgrid(xs, ys, indexing="xy"), dim=-1).expand(6, 40, 50, 2)
    ref = F.grid_sample(a.reshape(6, 1, 7, 9), grid, mode="bilinear", padding_mode="border", align_corners=True)
    torch.testing.assert_close(up, ref.reshape(2, 3, 40, 50), rtol=1e-12, atol=1e-12)


def test_proportional_upsampling_is_torch_bilinear():
    a = torch.rand(1, 7, 9, generator=torch.Generator().manual_seed(1))
    up = attention_to_input(a, geometry="proportional", **SMALL)
    ref = F.interpolate(a[None], size=(40, 50), mode="bilinear", align_corners=False)[0]
    assert torch.equal(up, ref)


@pytest.mark.parametrize("geometry", ["receptive", "proportional"])
def test_round_trip_recovers_the_box_within_half_a_cell(geometry):
    """Label map -> attention_to_input -> >= 0.5 gives back the box (module docstring of snn_cl.labels.maps)."""
    H, W = 130, 173
    rows, cols = cell_centres((H, W), geometry=geometry)
    s_y, s_x = rows[1] - rows[0], cols[1] - cols[0]
    slack = 0.0 if geometry == "receptive" else 1.0  # c +- s/2 are pixel centres only in the receptive geometry
    py, px = np.arange(H) + 0.5, np.arange(W) + 0.5
    rng = np.random.default_rng(0)
    tested = bounded = 0
    while bounded < 25:
        x1, x2 = np.sort(rng.uniform(0, W, 2))
        y1, y2 = np.sort(rng.uniform(0, H, 2))
        y = label_map([[x1, y1, x2, y2]], (H, W), geometry=geometry)
        on_rows, on_cols = y.sum(1).nonzero().squeeze(1), y.sum(0).nonzero().squeeze(1)
        if (
            not len(on_rows)
            or not len(on_cols)
            or on_rows[0] == 0
            or on_cols[0] == 0
            or on_rows[-1] == len(rows) - 1
            or on_cols[-1] == len(cols) - 1
        ):
            continue  # empty, or touching the border cells (there the ones extend to the image edge)
        tested += 1
        sel = (attention_to_input(y, (H, W), geometry=geometry) >= 0.5).numpy()
        r, c = np.nonzero(sel)
        # nothing s/2 or more outside the box is selected
        assert py[r].min() >= y1 - s_y / 2 - 1e-9 and py[r].max() < y2 + s_y / 2 + 1e-9
        assert px[c].min() >= x1 - s_x / 2 - 1e-9 and px[c].max() < x2 + s_x / 2 + 1e-9
        # everything at least s inside is selected
        deep = ((py >= y1 + s_y) & (py < y2 - s_y))[:, None] & ((px >= x1 + s_x) & (px < x2 - s_x))[None, :]
        assert sel[deep].all()
        if len(on_rows) < 2 or len(on_cols) < 2:
            continue  # one cell wide: its profile peaks below 1 at the pixel centres (docstring)
        # the selection's bounding box has its edges within s/2 of the box's (plus < 1 px off-lattice)
        bounded += 1
        for got, want, half in (
            (py[r].min(), y1, s_y / 2),
            (py[r].max(), y2, s_y / 2),
            (px[c].min(), x1, s_x / 2),
            (px[c].max(), x2, s_x / 2),
        ):
            assert abs(got - want) <= half + slack + 1e-9
    assert tested > bounded  # some one-cell-wide boxes were checked for the first two properties too


def test_scale_boxes_sensor_to_network_input():
    boxes = np.array([[10.0, 20.0, 30.0, 41.0, 0.9]])
    for sensor in ((260, 346), SensorSize(width=346, height=260)):
        assert np.array_equal(scale_boxes(boxes, sensor, (130, 173)), [[5.0, 10.0, 15.0, 20.5, 0.9]])
    assert np.array_equal(scale_boxes([[8, 8, 16, 16]], (100, 200), (50, 50)), [[2, 4, 4, 8]])
    assert scale_boxes(np.zeros((0, 5)), (260, 346), (130, 173)).shape == (0, 5)


def test_bad_inputs_are_refused_with_clear_messages():
    with pytest.raises(ValueError, match="label_map: expected geometry 'receptive' or 'proportional'"):
        label_map([[0, 0, 1, 1]], geometry="nearest")
    with pytest.raises(ValueError, match=r"label_map: expected boxes of shape \[k, 4\]"):
        label_map([[0, 0, 1]])
    with pytest.raises(ValueError, match="label_map: expected boxes with x2 >= x1"):
        label_map([[5, 0, 1, 1]])
    with pytest.raises(ValueError, match="label_map: expected finite box coordinates"):
        label_map([[0, 0, np.nan, 1]])
    with pytest.raises(ValueError, match=r"label_map: expected kernel_size <= min\(height, width\) = 20"):
        label_map([], input_size=(20, 30))
    with pytest.raises(ValueError, match=r"expected input_size to be a \(height, width\) pair"):
        label_map([], input_size=130)
    with pytest.raises(
        ValueError,
        match=r"attention_to_input: expected attention of shape \[..., D_x, D_y\] = "
        r"\[..., 21, 29\]",
    ):
        attention_to_input(torch.zeros(29, 21))
    with pytest.raises(ValueError, match="attention_to_input: expected a floating-point torch.Tensor"):
        attention_to_input(torch.zeros(21, 29, dtype=torch.int64))
    with pytest.raises(ValueError, match="scale_boxes: expected from_size height to be a positive int"):
        scale_boxes([[0, 0, 1, 1]], (0, 346), (130, 173))


# boxes in the border band the receptive fields' centres (15..115 rows, 15..155 columns at 130 x 173)
# do not reach: every side, every corner, and one narrower than the 5-px spacing in the middle
BAND_BOXES = {
    "top": [60.0, 0.0, 75.0, 12.0],
    "bottom": [60.0, 118.0, 75.0, 130.0],
    "left": [0.0, 40.0, 13.0, 80.0],
    "right": [158.0, 40.0, 173.0, 80.0],
    "top-left": [0.0, 0.0, 12.0, 12.0],
    "top-right": [161.0, 0.0, 173.0, 11.0],
    "bottom-left": [0.0, 120.0, 10.0, 130.0],
    "bottom-right": [165.0, 122.0, 173.0, 130.0],
    "thin": [51.0, 52.0, 54.0, 58.0],
}


@pytest.mark.parametrize("where", sorted(BAND_BOXES))
def test_every_box_rule_gives_band_people_the_cells_whose_receptive_fields_hold_them(where):
    box = np.array([BAND_BOXES[where]])
    assert label_map(box).sum() == 0  # the centre rule shows the learner nobody here
    assert boxes_without_cells(box).tolist() == [True]
    y = label_map(box, rule="every_box")
    assert boxes_without_cells(box, rule="every_box").tolist() == [False]
    rows, cols = np.nonzero(y.numpy())
    assert len(rows) >= 1
    x1, y1, x2, y2 = box[0]
    # each cell set is the nearest one to the box's centre along the axis the box missed, and its
    # 30 x 30 receptive field [5i, 5i + 30) overlaps the box
    for i, j in zip(rows, cols):
        assert 5 * i < y2 and 5 * i + 30 > y1 and 5 * j < x2 and 5 * j + 30 > x1
    centres_r, centres_c = cell_centres((130, 173))
    assert set(rows) == {int(np.abs(centres_r - (y1 + y2) / 2).argmin())} or (centres_r[rows] >= y1).all()
    assert set(cols) == {int(np.abs(centres_c - (x1 + x2) / 2).argmin())} or (centres_c[cols] >= x1).all()


def test_every_box_rule_keeps_the_centre_cells_of_boxes_that_hold_some():
    inner = np.array([[40.0, 30.0, 80.0, 100.0]])
    assert torch.equal(label_map(inner, rule="every_box"), label_map(inner))
    # a wide person in the top band: all columns its centres cover, in the top row of cells
    wide = np.array([[40.0, 2.0, 80.0, 12.0]])
    y = label_map(wide, rule="every_box")
    rows, cols = np.nonzero(y.numpy())
    assert set(rows) == {0}
    assert sorted(set(cols)) == [j for j in range(29) if 40 <= 5 * j + 15 < 80]


def test_every_box_rule_gives_nothing_to_a_box_outside_the_image():
    outside = np.array([[-20.0, 10.0, -5.0, 40.0], [180.0, 10.0, 200.0, 40.0]])
    assert label_map(outside, rule="every_box").sum() == 0
    assert boxes_without_cells(outside, rule="every_box").tolist() == [True, True]
    with pytest.raises(ValueError, match="rule to be one of"):
        label_map(outside, rule="nearest")


@pytest.mark.parametrize("geometry", ["receptive", "proportional"])
def test_through_grid_keeps_a_constant_map_and_the_leading_shape(geometry):
    maps = np.full((2, 3, 40, 50), 0.25, dtype=np.float32)
    out = through_grid(maps, 10, 5, geometry)
    assert isinstance(out, np.ndarray) and out.dtype == np.float32 and out.shape == maps.shape
    np.testing.assert_allclose(out, 0.25, rtol=1e-6)
    # a tensor comes back as a tensor; normalise brings each map's cells to a maximum of 1, zeros stay zero
    t = torch.zeros(2, 40, 50, dtype=torch.float64)
    t[0] = 3.0
    normed = through_grid(t, 10, 5, geometry, normalise=True)
    assert isinstance(normed, torch.Tensor) and normed.dtype == torch.float64
    torch.testing.assert_close(normed[0], torch.ones(40, 50, dtype=torch.float64))
    assert normed[1].abs().max() == 0


def test_through_grid_cells_are_receptive_field_means():
    """Odd l puts the receptive centres 2 i + 2.5 on pixel centres (row 2 i + 2): there the output is
    exactly the mean of the cell's l x l patch, computed here by hand."""
    rng = np.random.default_rng(3)
    density = rng.random((20, 24)).astype(np.float32)
    out = through_grid(density, kernel_size=5, stride=2)
    rows, cols = (20 - 5) // 2 + 1, (24 - 5) // 2 + 1
    for i in range(rows):
        for j in range(cols):
            assert out[2 * i + 2, 2 * j + 2] == pytest.approx(
                density[2 * i : 2 * i + 5, 2 * j : 2 * j + 5].mean(), rel=1e-5
            )
    # an event in one pixel lights only the cells whose patch holds it, and nothing beyond their centres' span
    one = np.zeros((20, 24), dtype=np.float32)
    one[10, 12] = 1.0
    spread = through_grid(one, kernel_size=5, stride=2)
    assert spread[10, 12] == pytest.approx(1 / 25 * 1.0, rel=1e-5)  # cells i, j = 4, 5 hold it; row 10 = 2*4+2
    assert spread[:4].max() == 0 and spread[:, :6].max() == 0


def test_through_grid_refuses_bad_maps():
    with pytest.raises(ValueError, match=r"through_grid: expected floating-point maps"):
        through_grid(torch.zeros(40, 50, dtype=torch.int64))
    with pytest.raises(ValueError, match=r"through_grid: expected kernel_size <= min\(height, width\) = 8"):
        through_grid(np.zeros((8, 9)))


def test_a_grid_geometry_is_one_checked_value_giving_what_the_loose_arguments_give():
    from snn_cl.labels import GridGeometry

    boxes = np.array([[3.0, 4.0, 21.0, 30.0], [40.0, 1.0, 44.0, 6.0]])
    for geometry in ("receptive", "proportional"):
        grid = GridGeometry(SMALL["input_size"], SMALL["kernel_size"], SMALL["stride"], geometry)
        loose = dict(SMALL, geometry=geometry)
        assert grid.grid == tuple(label_map(boxes, **loose).shape)
        for rule in ("centre", "every_box", "core"):
            assert torch.equal(grid.label_map(boxes, rule=rule), label_map(boxes, rule=rule, **loose))
            np.testing.assert_array_equal(
                grid.boxes_without_cells(boxes, rule=rule), boxes_without_cells(boxes, rule=rule, **loose)
            )
        a = torch.rand(*grid.grid)
        assert torch.equal(grid.to_input(a), attention_to_input(a, **loose))
        for mine, theirs in zip(grid.cell_centres(), cell_centres(**loose)):
            np.testing.assert_array_equal(mine, theirs)
    with pytest.raises(ValueError, match=r"^GridGeometry: expected kernel_size <= min\(height, width\) = 20, got 30$"):
        GridGeometry((20, 30), 30, 5)
    with pytest.raises(ValueError, match=r"^GridGeometry: expected geometry 'receptive' or 'proportional'"):
        GridGeometry((20, 30), 10, 5, "nearest")
