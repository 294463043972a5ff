"""Procedural synthetic scenes: an indoor-like room under camera ego-motion with walking people.

Download-free data with **exact** ground truth, for tests and quick demos (docs/data.md):

* a textured background canvas larger than the view (walls with panels and posters, shelves
  with objects, benches, a tiled floor, multi-scale noise texture), generated from the seed;
* camera ego-motion: a smooth zooming and panning crop window over the canvas
  (:func:`snn_cl.data.trajectory.smooth_crop_trajectory`), rendered at the sensor size;
* one or more walking people drawn as articulated figures (head, torso, upper/lower arms and
  legs swinging with a gait phase, vertical bob), walking back and forth across the floor, so
  their events come from limbs moving non-rigidly, unlike the rigid background motion;
* exact boxes: the bounding box of each person's drawn pixels (anti-aliased coverage > 0),
  computed from the drawing itself, in sensor pixels;
* frames rendered at ``render_fps`` (default 500) and fed straight to the DVS emulator (no
  optical flow needed), RGB frames for the oracle at ``rgb_fps`` (default 20), same size as
  the sensor.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from snn_cl._optional import require
from snn_cl.events.emulator import DVSEmulator, EmulatorParams
from snn_cl.events.types import SensorSize, empty_events

from .sequence import Sequence, load_or_build
from .trajectory import crop_window, smooth_crop_trajectory

cv2 = require("cv2", "snn_cl.data.synthetic")

__all__ = [
    "SyntheticParams",
    "SyntheticScene",
    "Walker",
    "load_synthetic_sequence",
    "make_synthetic_sequence",
    "make_room_canvas",
]


@dataclass(frozen=True)
class SyntheticParams:
    """Parameters of a synthetic scene.

    Attributes:
        sensor_width, sensor_height: view / sensor size (DAVIS346 346×260 by default).
        world_scale: canvas size relative to the sensor (the view at zoom 1 sees the whole
            canvas shrunk by this factor).
        render_fps: rate of the frames fed to the emulator (500 → 2 ms steps).
        rgb_fps: rate of the RGB frames / boxes for the oracle; ``render_fps / rgb_fps`` must
            be an integer.
        pan_speed_px_s: median camera-window speed in canvas pixels/s (0 = static camera).
        zoom_range: camera zoom range (1 = whole canvas in view).
        person_height: range of person heights as a fraction of the canvas height.
        walk_speed: range of walking speeds in person heights per second (≈ 0.75 for an adult
            at 1.3 m/s).
        emulator: :class:`~snn_cl.events.emulator.EmulatorParams`.
    """

    sensor_width: int = 346
    sensor_height: int = 260
    world_scale: float = 1.6
    render_fps: float = 500.0
    rgb_fps: float = 20.0
    pan_speed_px_s: float = 25.0
    zoom_range: tuple = (1.0, 1.3)
    person_height: tuple = (0.38, 0.55)
    walk_speed: tuple = (0.5, 0.9)
    emulator: EmulatorParams = field(default_factory=EmulatorParams)

    def __post_init__(self):
        if not isinstance(self.emulator, EmulatorParams):
            raise ValueError(f"SyntheticParams.emulator must be an EmulatorParams, got {type(self.emulator).__name__}")
        for name in ("sensor_width", "sensor_height"):
            if not (isinstance(getattr(self, name), (int, np.integer)) and getattr(self, name) >= 8):
                raise ValueError(f"SyntheticParams.{name} must be an integer >= 8, got {getattr(self, name)!r}")
        if not self.world_scale >= 1.0:
            raise ValueError(f"SyntheticParams.world_scale must be >= 1, got {self.world_scale!r}")
        if not (self.render_fps > 0 and self.rgb_fps > 0):
            raise ValueError(f"render_fps and rgb_fps must be positive, got {self.render_fps!r}, {self.rgb_fps!r}")
        ratio = self.render_fps / self.rgb_fps
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"render_fps / rgb_fps must be a whole number >= 1, got {self.render_fps} / {self.rgb_fps} = {ratio}"
            )
        if abs(1e6 / self.render_fps - round(1e6 / self.render_fps)) > 1e-6:
            raise ValueError(f"1e6 / render_fps must be a whole number of µs, got render_fps={self.render_fps}")
        for name in ("person_height", "walk_speed", "zoom_range"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ValueError(
                    f"SyntheticParams.{name} must be (low, high) with 0 < low <= high, got {getattr(self, name)!r}"
                )

    @property
    def sensor_size(self) -> SensorSize:
        return SensorSize(self.sensor_width, self.sensor_height)

    @property
    def canvas_size(self) -> tuple[int, int]:
        return int(round(self.sensor_width * self.world_scale)), int(round(self.sensor_height * self.world_scale))

    def replace(self, **changes) -> "SyntheticParams":
        return dataclasses.replace(self, **changes)


# ------------------------------------------------------------------------------ background
def _noise_texture(rng, shape, scales=(3, 9, 27, 81), amplitudes=(6.0, 8.0, 10.0, 12.0)):
    """Multi-scale value noise (upsampled random grids), zero mean, in grey levels."""
    h, w = shape
    out = np.zeros((h, w), np.float32)
    for scale, amp in zip(scales, amplitudes):
        grid = rng.standard_normal((h // scale + 2, w // scale + 2)).astype(np.float32)
        out += amp * cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC)
    return out


def _colour(rng, lo=40, hi=220):
    return tuple(int(c) for c in rng.integers(lo, hi, 3))


#: narrowest canvas the furniture (benches up to 139 px, shelves up to 119 px wide) is drawn at
_MIN_DRAW_WIDTH = 140


def make_room_canvas(width: int, height: int, seed: int = 0) -> tuple[np.ndarray, int]:
    """A procedural indoor-like RGB canvas: walls, panels, posters, shelves, benches, tiled floor.

    Returns ``(canvas uint8 [H, W, 3], floor_y)``, ``floor_y`` the row where the wall meets the floor.
    A canvas narrower than 140 px (a small test sensor) is drawn at 140 px wide and shrunk.
    """
    width, height = int(width), int(height)
    if width < 1 or height < 1:
        raise ValueError(f"canvas size must be positive, got {width}x{height}")
    if width < _MIN_DRAW_WIDTH:
        scale = _MIN_DRAW_WIDTH / width
        big, big_floor = make_room_canvas(_MIN_DRAW_WIDTH, max(1, int(round(height * scale))), seed)
        canvas = cv2.resize(big, (width, height), interpolation=cv2.INTER_AREA)
        return canvas, min(int(round(big_floor * height / big.shape[0])), height - 1)
    rng = np.random.default_rng(seed)
    canvas = np.zeros((height, width, 3), np.uint8)
    floor_y = int(height * rng.uniform(0.5, 0.6))
    canvas[:floor_y] = _colour(rng, 120, 210)
    canvas[floor_y:] = _colour(rng, 60, 150)
    # wall panels (vertical seams) and a skirting board
    x = int(rng.integers(20, 60))
    while x < width:
        cv2.line(canvas, (x, 0), (x, floor_y), _colour(rng, 60, 140), int(rng.integers(1, 4)))
        x += int(rng.integers(50, 110))
    cv2.rectangle(canvas, (0, floor_y - 8), (width, floor_y), _colour(rng, 30, 90), -1)
    # floor tiles
    tile = int(rng.integers(24, 44))
    line_colour = _colour(rng, 30, 100)
    for ty in range(floor_y, height, tile // 2):
        cv2.line(canvas, (0, ty), (width, ty), line_colour, 1)
    for tx in range(int(rng.integers(0, tile)), width, tile):
        cv2.line(canvas, (tx, floor_y), (tx + int(0.3 * (tx - width / 2)), height), line_colour, 1)
    # posters / doors on the wall
    for _ in range(int(rng.integers(2, 5))):
        pw, ph = int(rng.integers(25, 70)), int(rng.integers(30, 90))
        px, py = int(rng.integers(0, width - pw)), int(rng.integers(5, max(6, floor_y - ph - 10)))
        cv2.rectangle(canvas, (px, py), (px + pw, py + ph), _colour(rng), -1)
        cv2.rectangle(canvas, (px, py), (px + pw, py + ph), _colour(rng, 10, 80), 2)
        for _ in range(3):  # some print on it
            cv2.line(
                canvas,
                (px + 4, py + int(rng.integers(4, ph - 4))),
                (px + pw - 4, py + int(rng.integers(4, ph - 4))),
                _colour(rng),
                2,
            )
    # shelves with objects
    for _ in range(int(rng.integers(2, 4))):
        sw, sh = int(rng.integers(60, 120)), int(rng.integers(60, max(61, floor_y - 20)))
        sx = int(rng.integers(0, width - sw))
        sy = floor_y - sh
        wood = _colour(rng, 60, 140)
        cv2.rectangle(canvas, (sx, sy), (sx + sw, floor_y), wood, 3)
        n_planks = int(rng.integers(2, 5))
        for k in range(1, n_planks + 1):
            py = sy + int(k * sh / (n_planks + 1))
            cv2.line(canvas, (sx, py), (sx + sw, py), wood, 3)
            ox = sx + 4
            while ox < sx + sw - 8:  # books and boxes standing on the plank
                ow, oh = int(rng.integers(4, 16)), int(rng.integers(8, max(9, int(sh / (n_planks + 1)) - 4)))
                cv2.rectangle(canvas, (ox, py - oh), (min(ox + ow, sx + sw - 3), py - 2), _colour(rng), -1)
                ox += ow + int(rng.integers(1, 5))
    # benches on the floor
    for _ in range(int(rng.integers(1, 3))):
        bw = int(rng.integers(70, 140))
        bx = int(rng.integers(0, width - bw))
        by = floor_y + int(rng.integers(5, max(6, (height - floor_y) // 3)))
        colour = _colour(rng, 40, 160)
        cv2.rectangle(canvas, (bx, by), (bx + bw, by + 8), colour, -1)
        cv2.rectangle(canvas, (bx, by - 22), (bx + bw, by - 16), colour, -1)  # back rest
        for lx in (bx + 5, bx + bw - 9):
            cv2.rectangle(canvas, (lx, by + 8), (lx + 4, by + 26), _colour(rng, 20, 80), -1)
    texture = _noise_texture(rng, (height, width))
    canvas = np.clip(canvas.astype(np.float32) + texture[..., None], 0, 255)
    # soft edges: the drawing is at canvas resolution, the view shrinks it by up to world_scale
    canvas = cv2.GaussianBlur(canvas, (0, 0), 0.6)
    return np.clip(canvas + 0.5, 0, 255).astype(np.uint8), floor_y


# ------------------------------------------------------------------------------ people
# one step = the feet's spread at full swing: 2 · leg (0.5 h) · sin(28°) ≈ 0.47 h; a gait cycle is
# two steps, so cadence = speed / (2 · step) keeps the stance foot nearly still on the floor
_SWING = math.radians(28.0)  # hip angle at the ends of a step
_STEP_LENGTH = 2 * 0.5 * math.sin(_SWING)


@dataclass(frozen=True)
class Walker:
    """One walking person, in canvas coordinates.

    ``x_start`` and ``foot_y`` place the feet at t = 0; the person walks at ``speed`` px/s
    back and forth between ``x_min`` and ``x_max`` (turning at the ends); ``height`` in px;
    ``cadence_hz`` gait cycles per second; colours RGB.
    """

    x_start: float
    foot_y: float
    height: float
    speed: float
    direction: int
    x_min: float
    x_max: float
    cadence_hz: float
    phase: float
    skin: tuple
    shirt: tuple
    trousers: tuple
    hair: tuple

    def skeleton(self, t_s: float) -> dict:
        """Joint positions (canvas px) at ``t_s``: the articulated gait.

        Each leg spends half of the gait cycle in stance — straight, its foot on the floor and
        moving back relative to the hip at exactly the walking speed, so it stays still on the
        ground — and half in swing, where the foot returns forward along a cosine while the knee
        flexes up to 40°.  The hip rides on the straight stance leg (its natural bob); each arm
        swings opposite to the leg on its side.
        """
        x, facing = self._x_and_facing(t_s)
        h = self.height
        leg = 0.5 * h
        half_step = leg * math.sin(_SWING)  # foot ahead of / behind the hip at the ends of a step
        cycles = self.cadence_hz * t_s + self.phase / (2 * np.pi)
        legs = {}
        for side, offset in (("near", 0.0), ("far", 0.5)):
            u = (cycles + offset) % 1.0
            if u < 0.5:  # stance: the foot travels back linearly, -4·half_step·cadence = -speed
                legs[side] = (half_step * (1.0 - 4.0 * u), 0.0, True)
            else:  # swing: the foot comes forward smoothly, the knee flexes
                progress = (u - 0.5) / 0.5
                legs[side] = (
                    -half_step * math.cos(np.pi * progress),
                    math.radians(40.0) * math.sin(np.pi * progress),
                    False,
                )
        stance_reach = next(reach for reach, _, on_floor in legs.values() if on_floor)
        hip_y = self.foot_y - math.sqrt(leg * leg - stance_reach * stance_reach)
        hip = np.array([x, hip_y])
        shoulder = np.array([x + facing * 0.02 * h, hip_y - 0.31 * h])
        head = np.array([x + facing * 0.03 * h, hip_y - 0.42 * h])

        def limb(root, angle, bend, l1, l2):
            # angles from the downward vertical, positive = forward (towards the facing side)
            knee = root + l1 * np.array([facing * math.sin(angle), math.cos(angle)])
            end = knee + l2 * np.array([facing * math.sin(angle - bend), math.cos(angle - bend)])
            return knee, end

        joints = {"hip": hip, "shoulder": shoulder, "head": head}
        for side, (reach, knee_bend, _) in legs.items():
            thigh = math.asin(max(-1.0, min(1.0, reach / leg)))
            joints[f"knee_{side}"], joints[f"foot_{side}"] = limb(hip, thigh, knee_bend, 0.25 * h, 0.25 * h)
            arm = -0.8 * thigh  # opposite to the same side's leg
            elbow_bend = math.radians(20.0 + 15.0 * max(0.0, arm / _SWING))
            joints[f"elbow_{side}"], joints[f"hand_{side}"] = limb(shoulder, arm, -elbow_bend, 0.16 * h, 0.15 * h)
        return joints

    def _x_and_facing(self, t_s: float) -> tuple[float, int]:
        span = self.x_max - self.x_min
        period = 2 * span
        offset = self.x_start - self.x_min if self.direction > 0 else period - (self.x_start - self.x_min)
        q = (offset + self.speed * t_s) % period
        if q <= span:
            return self.x_min + q, 1
        return self.x_min + period - q, -1


_SHIFT = 4  # cv2 drawing with 4 fractional bits: sub-pixel positions, smooth motion
_ONE = 1 << _SHIFT


def _pt(p, origin, scale):
    return (int(round((p[0] * scale - origin[0]) * _ONE)), int(round((p[1] * scale - origin[1]) * _ONE)))


def _draw_walker(frame: np.ndarray, walker: Walker, t_s: float, to_view):
    """Draw one walker into ``frame`` (uint8 RGB, in place; OpenCV's anti-aliased drawing blends
    the edges with the background).

    ``to_view = (x0, y0, scale)``: view = (canvas - (x0, y0)) * scale.  Returns ``None`` when
    the walker is out of view, else ``(coverage, (x, y))``: the same primitives drawn in 255 on
    a uint8 layer over a region of interest (> 0 exactly where a frame pixel was touched) and
    that region's top-left corner in the frame.
    """
    x0, y0, scale = to_view
    joints = walker.skeleton(t_s)
    h = walker.height * scale
    pts = np.array([j for j in joints.values()]) - np.array([x0, y0])
    pts *= scale
    pad = 0.12 * h + 4
    height, width = frame.shape[:2]
    rx0 = max(int(math.floor(pts[:, 0].min() - pad)), 0)
    ry0 = max(int(math.floor(pts[:, 1].min() - pad)), 0)
    rx1 = min(int(math.ceil(pts[:, 0].max() + pad)), width)
    ry1 = min(int(math.ceil(pts[:, 1].max() + pad)), height)
    if rx1 <= rx0 or ry1 <= ry0:
        return None
    roi = np.ascontiguousarray(frame[ry0:ry1, rx0:rx1])  # cv2 draws into contiguous arrays only
    coverage = np.zeros(roi.shape[:2], np.uint8)
    origin = (rx0 + x0 * scale, ry0 + y0 * scale)  # canvas * scale - origin = roi coordinates

    def P(name):
        return _pt(joints[name], origin, scale)

    leg_w = max(1, int(round(0.075 * h)))
    arm_w = max(1, int(round(0.05 * h)))
    darker = tuple(0.75 * c for c in walker.trousers)
    parts = [
        ("line", ("shoulder", "elbow_far", "hand_far"), arm_w, tuple(0.8 * c for c in walker.shirt)),
        ("line", ("hip", "knee_far", "foot_far"), leg_w, darker),
        ("torso", None, None, walker.shirt),
        ("line", ("hip", "knee_near", "foot_near"), leg_w, walker.trousers),
        ("line", ("shoulder", "elbow_near", "hand_near"), arm_w, walker.shirt),
        ("head", None, None, walker.skin),
        ("hair", None, None, walker.hair),
    ]
    for kind, names, thickness, colour in parts:
        colour = tuple(float(c) for c in colour)
        for layer, value in ((roi, colour), (coverage, 255)):
            if kind == "line":
                a, b, c = (P(n) for n in names)
                cv2.line(layer, a, b, value, thickness, cv2.LINE_AA, _SHIFT)
                cv2.line(layer, b, c, value, thickness, cv2.LINE_AA, _SHIFT)
            elif kind == "torso":
                sh, hp = np.array(P("shoulder"), float), np.array(P("hip"), float)
                centre = tuple(int(v) for v in (sh + hp) / 2)
                length = float(np.hypot(*(sh - hp)))
                angle = math.degrees(math.atan2(sh[1] - hp[1], sh[0] - hp[0]))
                axes = (int(length / 2 + 0.04 * h * _ONE), int(0.085 * h * _ONE))
                cv2.ellipse(layer, centre, axes, angle, 0, 360, value, -1, cv2.LINE_AA, _SHIFT)
            elif kind == "head":
                cv2.circle(layer, P("head"), int(0.065 * h * _ONE), value, -1, cv2.LINE_AA, _SHIFT)
            else:  # hair: the top half of the head
                cv2.ellipse(
                    layer,
                    P("head"),
                    (int(0.067 * h * _ONE), int(0.045 * h * _ONE)),
                    0,
                    180,
                    360,
                    value,
                    -1,
                    cv2.LINE_AA,
                    _SHIFT,
                )
    frame[ry0:ry1, rx0:rx1] = roi
    return coverage, (rx0, ry0)


def _mask_box(mask: np.ndarray, offset=(0, 0)) -> np.ndarray | None:
    """``[x1, y1, x2, y2]`` (continuous pixel edges) of the pixels where ``mask > 0``."""
    cols = np.flatnonzero(mask.max(axis=0) > 0)
    if cols.size == 0:
        return None
    rows = np.flatnonzero(mask.max(axis=1) > 0)
    ox, oy = offset
    return np.array([cols[0] + ox, rows[0] + oy, cols[-1] + 1 + ox, rows[-1] + 1 + oy], dtype=np.float64)


class SyntheticScene:
    """A seeded room, camera trajectory and walkers; :meth:`render` draws the view at any time."""

    def __init__(self, duration_s: float, n_people: int = 1, seed: int = 0, params: SyntheticParams | None = None):
        self.params = SyntheticParams() if params is None else params
        if not (isinstance(n_people, (int, np.integer)) and n_people >= 0):
            raise ValueError(f"n_people must be an integer >= 0, got {n_people!r}")
        if not duration_s > 0:
            raise ValueError(f"duration_s must be positive, got {duration_s!r}")
        self.duration_s = float(duration_s)
        self.n_people = int(n_people)
        self.seed = int(seed)
        p = self.params
        cw, ch = p.canvas_size
        self.canvas, self.floor_y = make_room_canvas(cw, ch, seed)
        sensor = p.sensor_size
        self.trajectory = smooth_crop_trajectory(
            self.duration_s,
            (cw, ch),
            (sensor.width, sensor.height),
            pan_speed_px_s=p.pan_speed_px_s,
            zoom_range=p.zoom_range,
            seed=seed + 7919,
        )
        rng = np.random.default_rng([seed, 1])
        self.walkers = []
        for _ in range(self.n_people):
            height = rng.uniform(*p.person_height) * ch
            foot_y = rng.uniform(self.floor_y + 0.25 * (ch - self.floor_y), ch - 0.04 * ch)
            margin = 0.1 * cw
            speed = rng.uniform(*p.walk_speed) * height
            self.walkers.append(
                Walker(
                    x_start=rng.uniform(margin, cw - margin),
                    foot_y=foot_y,
                    height=height,
                    speed=speed,
                    direction=int(rng.choice([-1, 1])),
                    x_min=margin,
                    x_max=cw - margin,
                    cadence_hz=speed / (2 * _STEP_LENGTH * height),
                    phase=rng.uniform(0, 2 * np.pi),
                    skin=_colour(rng, 120, 240),
                    shirt=_colour(rng, 20, 240),
                    trousers=_colour(rng, 20, 160),
                    hair=_colour(rng, 10, 90),
                )
            )
        self.walkers.sort(key=lambda w: w.foot_y)  # far (higher on the floor) first

    def render(self, t_s: float, draw_people: bool = True, return_masks: bool = False):
        """The view at ``t_s``: ``(rgb uint8 [H, W, 3], boxes [k, 4], masks)``.

        ``boxes`` (and, with ``return_masks``, ``masks``: full-size uint8 coverage maps) hold
        the visible people only (those with drawn pixels in view), in sensor pixels; each box
        is the bounding box of that person's own drawn pixels, occluded parts included (people
        are drawn far to near).
        """
        sensor = self.params.sensor_size
        window = self.trajectory.window_at(t_s)
        frame = crop_window(self.canvas, window, (sensor.width, sensor.height), antialias=False)
        boxes, masks = [], []
        if draw_people:
            scale = sensor.width / window[2]
            for walker in self.walkers:
                drawn = _draw_walker(frame, walker, t_s, (window[0], window[1], scale))
                box = None if drawn is None else _mask_box(*drawn)
                if box is not None:
                    boxes.append(box)
                    if return_masks:
                        coverage, (x, y) = drawn
                        mask = np.zeros(frame.shape[:2], np.uint8)
                        mask[y : y + coverage.shape[0], x : x + coverage.shape[1]] = coverage
                        masks.append(mask)
        return frame, (np.stack(boxes) if boxes else np.zeros((0, 4))), masks


def make_synthetic_sequence(
    duration_s: float = 2.0,
    n_people: int = 1,
    seed: int = 0,
    params: SyntheticParams | None = None,
    progress: bool = False,
    name: str | None = None,
) -> Sequence:
    """A synthetic sequence: emulated events, RGB frames and exact person boxes.

    Frames are rendered every ``1 / render_fps`` s from 0 to ``duration_s`` and fed to
    :class:`~snn_cl.events.emulator.DVSEmulator`; every ``render_fps / rgb_fps``-th frame
    (from t = 0) is kept as an RGB frame with its boxes.
    """
    from tqdm.auto import tqdm

    t_build = time.perf_counter()
    scene = SyntheticScene(duration_s, n_people, seed, params)
    p = scene.params
    sensor = p.sensor_size
    dt_us = int(round(1e6 / p.render_fps))
    rgb_every = int(round(p.render_fps / p.rgb_fps))
    n_render = int(math.floor(duration_s * 1e6 / dt_us + 1e-9)) + 1
    emulator = DVSEmulator(sensor.height, sensor.width, p.emulator)
    chunks, rgb_frames, rgb_times, boxes = [], [], [], []
    for i in tqdm(range(n_render), disable=not progress, desc=name or "synthetic", unit="frame"):
        t_us = i * dt_us
        keep = i % rgb_every == 0
        frame, frame_boxes, _ = scene.render(t_us * 1e-6)
        chunk = emulator.feed(cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY), t_us)
        if chunk.size:
            chunks.append(chunk)
        if keep:
            rgb_frames.append(frame)
            rgb_times.append(t_us)
            boxes.append(frame_boxes)
    events = np.concatenate(chunks) if chunks else empty_events(0)
    metadata = {
        "source": "synthetic",
        "builder": "synthetic",
        "seed": int(seed),
        "n_people": int(n_people),
        "duration_s": float(duration_s),
        "params": dataclasses.asdict(p),
        "emulator_params": dataclasses.asdict(p.emulator),
        "trajectory": scene.trajectory.summary(),
        "walkers": [dataclasses.asdict(w) for w in scene.walkers],
        "build_time_s": time.perf_counter() - t_build,
    }
    return Sequence(
        events,
        sensor,
        np.stack(rgb_frames),
        np.array(rgb_times, dtype=np.int64),
        boxes,
        None,
        metadata,
        name or f"synthetic-s{seed}-p{n_people}",
    )


#: The sources that decide a scene's pixels and events: a change to any of them is a new build.
_RENDERER_SOURCES = (
    Path(__file__),
    Path(__file__).with_name("trajectory.py"),
    Path(__file__).parent.parent / "events" / "emulator.py",
)


def _renderer_digest() -> str:
    digest = hashlib.sha256()
    for path in _RENDERER_SOURCES:
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def load_synthetic_sequence(
    duration_s: float,
    n_people: int = 1,
    seed: int = 0,
    params: SyntheticParams | None = None,
    cache_dir=None,
    rebuild: bool = False,
    progress: bool = False,
) -> Sequence:
    """:func:`make_synthetic_sequence` through the sequence cache: a scene rendered once is read back.

    A 120-s scene (``data=synthetic_paper``) takes ~3 min of CPU to render and 0.7-0.9 GB on disk (events and RGB frames);
    reading it back takes seconds.  The cache folder is ``cache_dir`` (default
    :func:`snn_cl.data.default_cache_dir`) ``/ synthetic-s<seed>-p<n_people>-d<duration>-<hash>``,
    keyed by the scene's arguments and parameters, the sha256 of the renderer's sources (this
    module, the trajectory and the emulator) and the OpenCV and NumPy versions (their drawing and
    resizing make the pixels); ``rebuild`` renders again even on a hit.
    """
    params = SyntheticParams() if params is None else params
    name = f"synthetic-s{int(seed)}-p{int(n_people)}"
    build_params = {
        "builder": "synthetic",
        "duration_s": float(duration_s),
        "n_people": int(n_people),
        "seed": int(seed),
        "params": dataclasses.asdict(params),
        "renderer_sha256": _renderer_digest(),
        "opencv_version": cv2.__version__,
        "numpy_version": np.__version__,
    }
    return load_or_build(
        f"{name}-d{float(duration_s):g}",
        build_params,
        lambda: make_synthetic_sequence(duration_s, n_people, seed, params, progress=progress, name=name),
        cache_dir=cache_dir,
        rebuild=rebuild,
    )
