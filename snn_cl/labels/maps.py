"""Label maps on the network's output grid, and the way back to input pixels (section ``wherethresh``).

The supervised signal of the paper is a *label map* ``y`` on the ``D_x x D_y`` grid of the attention
map (eq. ``dimension``), "ones inside the bounding box region and zeros outside", from oracle boxes
"normalized to the size of the output map"; the attention map is then "interpolated back to the input
size [H, W]" (section ``Proposed bio-inspired SNN-STDP architecture``).  Both directions need the
position, in input pixels, of each cell of the grid; this module fixes it once (the *geometry*) and
uses the same positions both ways, so the label map, the attention map and its interpolation back
to ``H x W`` describe the same places.

Coordinates: boxes are ``(x1, y1, x2, y2)`` in continuous input pixel coordinates, x = column,
y = row, pixel ``(r, c)`` covering ``x in [c, c + 1)``, ``y in [r, r + 1)`` (the convention of
:class:`snn_cl.data.Sequence` and :class:`snn_cl.labels.PersonOracle`).  Cell ``(i, j)`` of the grid is
row ``i`` (along H, ``i < D_x``) and column ``j`` (along W, ``j < D_y``).

Geometries (centres in continuous coordinates, row first):

* ``"receptive"`` (default): cell ``(i, j)`` is the patch the SNN codes, input pixels
  ``[d i, d i + l) x [d j, d j + l)``; its centre is ``(d i + l/2, d j + l/2)`` (pixel *index*
  ``d i + l/2 - 1/2``: 5 i + 15, i.e. pixel index 5 i + 14.5, at the paper's l = 30, d = 5).
* ``"proportional"``: the paper's words read literally, the box scaled to the map's size: cell
  centres at ``((i + 1/2) H / D_x, (j + 1/2) W / D_y)`` (6.19 i + 3.10 rows, 5.97 j + 2.98 columns at
  130 x 173 -> 21 x 29).  This puts a cell up to 11.9 px (rows) and 15.0 px (columns) away from the
  patch it codes at the map's borders; docs/lab/decisions.md, "Label-map geometry", has the numbers.

What agrees, exactly:

* :func:`label_map`: cell ``(i, j)`` is 1 when its centre lies in some box, half-open like the
  pixels: ``x1 <= x_c < x2`` and ``y1 <= y_c < y2`` (a box ``[a, b + 1)`` holding pixel columns
  ``a..b`` takes the cells whose centre lies in one of those pixels).
* :func:`attention_to_input` is linear between the same centres and constant beyond the outermost
  ones (for ``"proportional"`` this is ``F.interpolate(mode="bilinear", align_corners=False)``).
* Round trip: upsample a label map of one box and keep the pixels ``>= 0.5``.  With ``s`` the
  spacing of the centres (d, or H / D_x and W / D_y) and a box whose cells do not touch the map's
  border (there the constant extension carries the ones to the image edge): no selected pixel
  centre lies ``s/2`` or more outside the box; every pixel centre at least ``s`` inside it is
  selected; when the box holds at least two cell centres in each direction, the bounding box of the
  selected pixel centres has its edges within ``s/2`` of the box's (plus less than one pixel where
  the points ``c +- s/2`` are not pixel centres: they are for the receptive geometry at even l and
  odd d, e.g. l = 30, d = 5).  Bilinear interpolation is the product of a row and a column profile,
  so the corners are rounded (the product falls below 0.5 before either profile does), and a box
  one cell wide gives a narrower selection (at the pixel centres the one-cell profile peaks below 1:
  0.9 for the receptive geometry at d = 5).

The grid itself (``D_x x D_y`` patches of size ``l`` at stride ``d``) is the network's:
:func:`snn_cl.nn.patch_grid` from ``snn_cl.nn.dlbp``.  Importing it is an arrow down the layering
(nn < labels, :mod:`snn_cl`): the label maps follow the network's geometry, the network knows
nothing of labels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from snn_cl.events.types import SensorSize
from snn_cl.nn.dlbp import patch_grid

__all__ = [
    "GridGeometry",
    "GEOMETRIES",
    "LABEL_RULES",
    "cell_centres",
    "label_map",
    "boxes_without_cells",
    "attention_to_input",
    "through_grid",
    "scale_boxes",
]

#: the two ways of placing the grid's cells on the input (module docstring)
GEOMETRIES = ("receptive", "proportional")
#: which cells a box sets (:func:`label_map`)
LABEL_RULES = ("centre", "every_box", "core")
#: the part of a box that the ``core`` rule labels: its central half in width, three quarters in height
CORE_FRACTION = (0.5, 0.75)


def _core_boxes(b: np.ndarray) -> np.ndarray:
    """Each box shrunk about its centre to :data:`CORE_FRACTION` of its width and height."""
    cx, cy = (b[:, 0] + b[:, 2]) / 2, (b[:, 1] + b[:, 3]) / 2
    hw, hh = (b[:, 2] - b[:, 0]) * CORE_FRACTION[0] / 2, (b[:, 3] - b[:, 1]) * CORE_FRACTION[1] / 2
    return np.stack([cx - hw, cy - hh, cx + hw, cy + hh], axis=1)


def _positive_int(where, name, value):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
        raise ValueError(f"{where}: expected {name} to be a positive int, got {value!r}")
    return int(value)


def _size(where, name, size):
    try:
        height, width = size
    except (TypeError, ValueError):
        raise ValueError(f"{where}: expected {name} to be a (height, width) pair, got {size!r}") from None
    return _positive_int(where, f"{name} height", height), _positive_int(where, f"{name} width", width)


def _grid(where, input_size, kernel_size, stride, geometry):
    height, width = _size(where, "input_size", input_size)
    kernel_size = _positive_int(where, "kernel_size", kernel_size)
    stride = _positive_int(where, "stride", stride)
    if kernel_size > min(height, width):
        raise ValueError(
            f"{where}: expected kernel_size <= min(height, width) = {min(height, width)}, got {kernel_size}"
        )
    if geometry not in GEOMETRIES:
        raise ValueError(f"{where}: expected geometry 'receptive' or 'proportional', got {geometry!r}")
    return height, width, kernel_size, stride


def _centres(height, width, kernel_size, stride, geometry):
    rows, cols = patch_grid(height, width, kernel_size, stride)
    i, j = np.arange(rows, dtype=np.float64), np.arange(cols, dtype=np.float64)
    if geometry == "receptive":
        return stride * i + kernel_size / 2, stride * j + kernel_size / 2
    # multiply before dividing: (i + 1/2) H is exact, so centres that are whole numbers come out whole
    return (i + 0.5) * height / rows, (j + 0.5) * width / cols


@dataclass(frozen=True)
class GridGeometry:
    """Where the network's cell grid lies on its input: one value for the label maps and the way back.

    ``input_size`` ``(H, W)`` of the network input, the SNN's patch size ``kernel_size`` (l) and
    ``stride`` (d), which set the ``D_x x D_y`` grid (eq. ``dimension``), and the ``geometry`` that
    places each cell on the input (``"receptive"`` or ``"proportional"``, module docstring).
    :attr:`snn_cl.learn.LearnerConfig.grid_geometry` is a learner's; the module functions
    (:func:`label_map`, :func:`attention_to_input`, ...) take the same four values loose.
    Checked when made (``ValueError`` naming the value).
    """

    input_size: tuple[int, int] = (130, 173)
    kernel_size: int = 30
    stride: int = 5
    geometry: str = "receptive"

    def __post_init__(self):
        height, width, kernel_size, stride = _grid(
            "GridGeometry", self.input_size, self.kernel_size, self.stride, self.geometry
        )
        object.__setattr__(self, "input_size", (height, width))
        object.__setattr__(self, "kernel_size", kernel_size)
        object.__setattr__(self, "stride", stride)

    @classmethod
    def _checked(cls, where: str, input_size, kernel_size, stride, geometry) -> GridGeometry:
        """The geometry of a module function's loose arguments, refused in ``where``'s name."""
        return cls(_grid(where, input_size, kernel_size, stride, geometry)[:2], kernel_size, stride, geometry)

    @property
    def grid(self) -> tuple[int, int]:
        """``(D_x, D_y)``: the cells of the attention map (eq. ``dimension``)."""
        return patch_grid(*self.input_size, self.kernel_size, self.stride)

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """:func:`cell_centres` of this grid."""
        return _centres(*self.input_size, self.kernel_size, self.stride, self.geometry)

    def label_map(self, boxes, *, rule: str = "centre", device=None) -> torch.Tensor:
        """:func:`label_map` of ``boxes`` on this grid."""
        return _label_map("GridGeometry.label_map", self, boxes, rule, device)

    def boxes_without_cells(self, boxes, *, rule: str = "centre") -> np.ndarray:
        """:func:`boxes_without_cells` on this grid."""
        return _boxes_without_cells("GridGeometry.boxes_without_cells", self, boxes, rule)

    def to_input(self, attention: torch.Tensor) -> torch.Tensor:
        """:func:`attention_to_input`: ``[..., D_x, D_y]`` maps interpolated back to ``[..., H, W]``."""
        return _attention_to_input("GridGeometry.to_input", self, attention)


def cell_centres(
    input_size, kernel_size: int = 30, stride: int = 5, geometry: str = "receptive"
) -> tuple[np.ndarray, np.ndarray]:
    """Centres of the grid's cells in continuous input coordinates: ``(rows [D_x], columns [D_y])``, float64.

    ``"receptive"``: ``d i + l/2`` (5 i + 15 at the paper's sizes); ``"proportional"``:
    ``(i + 1/2) H / D_x`` (6.19 i + 3.10 rows at 130 -> 21).  Subtract 1/2 for pixel indices.
    """
    return _centres(*_grid("cell_centres", input_size, kernel_size, stride, geometry), geometry)


def _as_boxes(where, boxes) -> np.ndarray:
    if isinstance(boxes, torch.Tensor):
        boxes = boxes.detach().cpu().numpy()
    b = np.asarray(boxes, dtype=np.float64)
    if b.size == 0:  # no boxes: keep a score column if the caller had one
        return np.zeros((0, b.shape[1] if b.ndim == 2 and b.shape[1] == 5 else 4), dtype=np.float64)
    if b.ndim != 2 or b.shape[1] not in (4, 5):
        raise ValueError(
            f"{where}: expected boxes of shape [k, 4] (x1, y1, x2, y2) or [k, 5] (with a score), got shape {b.shape}"
        )
    if not np.all(np.isfinite(b)):
        raise ValueError(f"{where}: expected finite box coordinates")
    if np.any(b[:, 2] < b[:, 0]) or np.any(b[:, 3] < b[:, 1]):
        raise ValueError(f"{where}: expected boxes with x2 >= x1 and y2 >= y1")
    return b


def _cells_of_boxes(b, rows, cols, height, width, rule):
    """``(in_rows [k, D_x], in_cols [k, D_y])``: the rows and columns of cells each box sets."""
    in_rows = (b[:, 1:2] <= rows) & (rows < b[:, 3:4])  # [k, D_x]
    in_cols = (b[:, 0:1] <= cols) & (cols < b[:, 2:3])  # [k, D_y]
    if rule == "every_box" and len(b):
        # a box that holds no cell centre along an axis takes the cell nearest to its centre on that
        # axis (of the box clipped to the image); a box wholly outside the image takes none
        on_image = (b[:, 2] > 0) & (b[:, 0] < width) & (b[:, 3] > 0) & (b[:, 1] < height)
        for inside, centres, lo, hi, size in ((in_rows, rows, 1, 3, height), (in_cols, cols, 0, 2, width)):
            mid = (np.clip(b[:, lo], 0, size) + np.clip(b[:, hi], 0, size)) / 2
            nearest = np.abs(mid[:, None] - centres[None, :]).argmin(axis=1)
            empty = ~inside.any(axis=1) & on_image
            inside[empty, nearest[empty]] = True
    return in_rows, in_cols


def label_map(
    boxes,
    input_size=(130, 173),
    kernel_size: int = 30,
    stride: int = 5,
    geometry: str = "receptive",
    *,
    rule: str = "centre",
    device=None,
) -> torch.Tensor:
    """The label map ``y`` (section ``wherethresh``): float32 ``[D_x, D_y]``, 1 inside a box, 0 outside.

    Args:
        boxes: ``[k, 4]`` ``(x1, y1, x2, y2)`` or ``[k, 5]`` oracle boxes (the score is ignored), in
            continuous input pixel coordinates (:func:`scale_boxes` maps sensor boxes there); ``k = 0``
            gives the all-zero map of a frame without people.  Boxes may extend beyond the input.
        input_size: ``(H, W)`` of the network input (130, 173).
        kernel_size: the SNN's patch size l (30), which with ``stride`` sets ``D_x x D_y`` (eq. ``dimension``).
        stride: the SNN's stride d (5).
        geometry: ``"receptive"`` or ``"proportional"`` (module docstring).
        rule: ``"centre"``: cell ``(i, j)`` is 1 when its centre ``(y_c, x_c)`` satisfies
            ``x1 <= x_c < x2`` and ``y1 <= y_c < y2`` for some box.  ``"every_box"``: the same, and
            along each axis on which a box holds no cell centre (a person in the border band the
            receptive fields' centres do not reach, rows < 15 or >= 115 and columns < 15 or >= 155
            at the paper's sizes, or one narrower than the 5-px spacing), the box takes the row
            (column) of cells nearest to its centre, so every person in the image has a cell whose
            receptive field holds part of it (docs/lab/decisions.md, "Labels for every person").
            ``"core"`` (beyond the paper): ``every_box`` on each box's core, its central half in
            width and three quarters in height (:data:`CORE_FRACTION`): centre-weighted targets,
            so that the map of two people side by side has a gap between them.
    """
    where = "label_map"
    return _label_map(
        where, GridGeometry._checked(where, input_size, kernel_size, stride, geometry), boxes, rule, device
    )


def _label_map(where: str, g: GridGeometry, boxes, rule: str, device) -> torch.Tensor:
    height, width = g.input_size
    if rule not in LABEL_RULES:
        raise ValueError(f"{where}: expected rule to be one of {LABEL_RULES}, got {rule!r}")
    b = _as_boxes(where, boxes)
    if rule == "core":
        b, rule = _core_boxes(b), "every_box"
    rows, cols = g.cell_centres()
    in_rows, in_cols = _cells_of_boxes(b, rows, cols, height, width, rule)
    inside = (in_rows[:, :, None] & in_cols[:, None, :]).any(axis=0)  # k = 0: all False
    return torch.from_numpy(inside.astype(np.float32)).to(device)


def boxes_without_cells(
    boxes,
    input_size=(130, 173),
    kernel_size: int = 30,
    stride: int = 5,
    geometry: str = "receptive",
    *,
    rule: str = "centre",
) -> np.ndarray:
    """bool ``[k]``: which boxes set no cell of the label map under ``rule`` (the people a learner is
    never shown but the scorer counts)."""
    where = "boxes_without_cells"
    return _boxes_without_cells(
        where, GridGeometry._checked(where, input_size, kernel_size, stride, geometry), boxes, rule
    )


def _boxes_without_cells(where: str, g: GridGeometry, boxes, rule: str) -> np.ndarray:
    height, width = g.input_size
    if rule not in LABEL_RULES:
        raise ValueError(f"{where}: expected rule to be one of {LABEL_RULES}, got {rule!r}")
    b = _as_boxes(where, boxes)
    if rule == "core":
        b, rule = _core_boxes(b), "every_box"
    in_rows, in_cols = _cells_of_boxes(b, *g.cell_centres(), height, width, rule)
    return ~(in_rows.any(axis=1) & in_cols.any(axis=1))


def _interpolation_matrix(n_pixels, centres, dtype, device) -> torch.Tensor:
    """``[n_pixels, D]``: linear interpolation between equally spaced ``centres`` at the pixel centres
    ``r + 1/2``, constant beyond the outermost ones (each row holds at most two weights, summing to 1)."""
    spacing = centres[1] - centres[0] if len(centres) > 1 else 1.0
    u = np.clip((np.arange(n_pixels) + 0.5 - centres[0]) / spacing, 0.0, len(centres) - 1)
    left = np.minimum(np.floor(u), max(len(centres) - 2, 0)).astype(np.int64)
    frac = u - left
    matrix = np.zeros((n_pixels, len(centres)), dtype=np.float64)
    rows = np.arange(n_pixels)
    matrix[rows, left] = 1.0 - frac
    if len(centres) > 1:
        matrix[rows, left + 1] += frac
    return torch.from_numpy(matrix).to(dtype=dtype, device=device)


def attention_to_input(
    attention: torch.Tensor, input_size=(130, 173), kernel_size: int = 30, stride: int = 5, geometry: str = "receptive"
) -> torch.Tensor:
    """Interpolate ``[..., D_x, D_y]`` maps back to the input, ``[..., H, W]``, with the label maps' geometry.

    ``"receptive"``: piecewise-linear between the cell centres ``d i + l/2`` (evaluated at the pixel
    centres ``r + 1/2``), constant beyond the outermost centres, as two small interpolation matrices
    (``A_rows @ map @ A_cols^T``, differentiable).  ``"proportional"``:
    ``F.interpolate(mode="bilinear", align_corners=False)``, which is the same construction on the
    proportional centres.  Output dtype and device are the input's.
    """
    where = "attention_to_input"
    return _attention_to_input(
        where, GridGeometry._checked(where, input_size, kernel_size, stride, geometry), attention
    )


def _attention_to_input(where: str, g: GridGeometry, attention: torch.Tensor) -> torch.Tensor:
    (height, width), kernel_size, stride, geometry = g.input_size, g.kernel_size, g.stride, g.geometry
    grid = g.grid
    if not isinstance(attention, torch.Tensor) or not attention.is_floating_point():
        got = attention.dtype if isinstance(attention, torch.Tensor) else type(attention).__name__
        raise ValueError(f"{where}: expected a floating-point torch.Tensor [..., D_x, D_y], got {got}")
    if attention.ndim < 2 or tuple(attention.shape[-2:]) != grid:
        raise ValueError(
            f"{where}: expected attention of shape [..., D_x, D_y] = [..., {grid[0]}, {grid[1]}] for "
            f"input_size {(height, width)}, kernel_size {kernel_size}, stride {stride}, got "
            f"{list(attention.shape)}"
        )
    if geometry == "proportional":
        lead = attention.shape[:-2]
        flat = attention.reshape(math.prod(lead), 1, *grid)
        return F.interpolate(flat, size=(height, width), mode="bilinear", align_corners=False).reshape(
            *lead, height, width
        )
    rows, cols = g.cell_centres()
    a_rows = _interpolation_matrix(height, rows, attention.dtype, attention.device)
    a_cols = _interpolation_matrix(width, cols, attention.dtype, attention.device)
    return a_rows @ attention @ a_cols.t()


def through_grid(maps, kernel_size: int = 30, stride: int = 5, geometry: str = "receptive", normalise: bool = False):
    """A per-pixel map seen at the network's resolution: ``[..., H, W]`` in, ``[..., H, W]`` out.

    Each cell of the grid takes the mean of its ``l x l`` receptive field at stride ``d`` (the patch
    the SNN codes), and the cells go back to pixels by :func:`attention_to_input`, the attention map's
    own interpolation.  Applied to the event-density reference this is the reference with the SNN's
    resolution and nothing learnt, which separates what the grid costs from what the learning adds
    (``experiments/background_response.py``, ``experiments/protocol_diagnostics.py``).
    ``normalise``: each map's cells divided by their maximum before the interpolation (all-zero maps
    stay zero).  A numpy array comes back as float32 numpy, a tensor as a tensor of its dtype.
    """
    where = "through_grid"
    as_numpy = not isinstance(maps, torch.Tensor)
    tensor = torch.from_numpy(np.asarray(maps, dtype=np.float32)) if as_numpy else maps
    if tensor.ndim < 2 or not tensor.is_floating_point():
        raise ValueError(f"{where}: expected floating-point maps [..., H, W], got {tensor.dtype} {list(tensor.shape)}")
    height, width, kernel_size, stride = _grid(where, tuple(tensor.shape[-2:]), kernel_size, stride, geometry)
    lead = tensor.shape[:-2]
    cells = F.avg_pool2d(tensor.reshape(-1, 1, height, width), kernel_size, stride)[:, 0]
    if normalise:
        cells = cells / cells.amax(dim=(1, 2), keepdim=True).clamp_min(torch.finfo(cells.dtype).tiny)
    out = attention_to_input(cells, (height, width), kernel_size, stride, geometry=geometry)
    out = out.reshape(*lead, height, width)
    return out.numpy() if as_numpy else out


def scale_boxes(boxes, from_size, to_size) -> np.ndarray:
    """Boxes scaled from one image size to another: float64 ``[k, 4]`` or ``[k, 5]`` (a score column is kept).

    ``from_size`` / ``to_size`` are ``(height, width)`` (or :class:`snn_cl.events.SensorSize`), e.g. the
    DAVIS346 sensor ``(260, 346)`` to the network input ``(130, 173)``.  A pure scale of the continuous
    coordinates, x by ``W_to / W_from`` and y by ``H_to / H_from``: for an exact integer factor this is
    what :func:`snn_cl.events.downsample_events` (``x // f``) does to the pixels.
    """
    where = "scale_boxes"
    h_from, w_from = _size(where, "from_size", from_size.shape if isinstance(from_size, SensorSize) else from_size)
    h_to, w_to = _size(where, "to_size", to_size.shape if isinstance(to_size, SensorSize) else to_size)
    b = _as_boxes(where, boxes).copy()
    b[:, [0, 2]] *= w_to / w_from
    b[:, [1, 3]] *= h_to / h_from
    return b
