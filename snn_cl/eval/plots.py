"""Figures of the evaluation: precision-recall curves (paper Figs. ``choosegamma``, ``chooselamu``,
``comparefin``) and attention maps with their boxes (Fig. ``florilege``).

Every figure is a plain :class:`matplotlib.figure.Figure` rendered by Agg, never a pyplot figure, so
nothing here touches pyplot's global state or needs a display: the ``*_figure`` functions return
one (e.g. for TensorBoard's ``SummaryWriter.add_figure``), the others write it to ``path`` through
:func:`snn_cl._atomic.atomic_path` (a reader never sees half an image) and return the path.
Images use the continuous pixel coordinates of the boxes: pixel ``(r, c)`` covers
``[c, c + 1) x [r, r + 1)``.
"""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np

from snn_cl._atomic import atomic_path
from snn_cl._optional import require

from .metrics import PRCurve, check_boxes, peak_f1
from .postprocess import Detection, check_attention, detect

Figure = require("matplotlib.figure", "snn_cl.eval.plots").Figure
Rectangle = require("matplotlib.patches", "snn_cl.eval.plots").Rectangle

__all__ = [
    "attention_figure",
    "attention_montage",
    "attention_montage_figure",
    "montage_indices",
    "dictionary_figure",
    "paired_differences_figure",
    "plot_paired_differences",
    "plot_pr_curves",
    "plot_seed_pr_curves",
    "pr_curves_figure",
    "seed_pr_curves_figure",
]

#: The F1 values of the faint iso-F1 lines behind the curves.
ISO_F1 = (0.2, 0.4, 0.6, 0.8)


def _save(figure: Figure, path, dpi: float) -> Path:
    path = Path(path)
    fmt = path.suffix[1:].lower()
    if not fmt:
        raise ValueError(f"expected path to end in an image suffix such as .png, got {str(path)!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        # the temporary name ends in .tmp: the format must be named
        figure.savefig(tmp, format=fmt, dpi=dpi)
    return path


def _others() -> list:
    """The registered metrics beside the peak F1 (:mod:`snn_cl.eval.registry`): each legend gives them too."""
    from .registry import HEADLINE, metrics

    return [m for m in metrics() if m.name != HEADLINE]


def _other_metrics(curve: PRCurve) -> str:
    return "".join(f", {m.label} {m(curve):.3f}" for m in _others())


def pr_curves_figure(
    curves: dict[str, PRCurve], title: str = "Precision vs. recall", figsize: tuple[float, float] = (6.0, 5.0)
) -> Figure:
    """Overlaid precision-recall curves, one per name, each with its peak F1 in the legend and marked
    on the curve; faint iso-F1 lines behind (recall on x, precision on y, as in the paper)."""
    if not isinstance(curves, dict) or not curves:
        raise ValueError("pr_curves_figure: expected curves to be a non-empty dict {name: PRCurve}")
    for name, curve in curves.items():
        if not isinstance(curve, PRCurve):
            raise ValueError(f"pr_curves_figure: curves[{name!r}] is a {type(curve).__name__}, expected a PRCurve")
    figure = Figure(figsize=figsize, layout="constrained")
    ax = figure.add_subplot()
    _iso_f1_lines(ax)
    for name, curve in curves.items():
        i = curve.peak_index
        (line,) = ax.plot(
            curve.recall,
            curve.precision,
            lw=1.6,
            label=f"{name} (peak F1 {peak_f1(curve):.3f} at d_th {curve.thresholds[i]:.2f}{_other_metrics(curve)})",
        )
        ax.plot(curve.recall[i], curve.precision[i], "o", color=line.get_color(), ms=6, mec="black", mew=0.6)
    ax.set(xlim=(0, 1.02), ylim=(0, 1.02), xlabel="recall", ylabel="precision", title=title)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower left", fontsize=8)
    return figure


def plot_pr_curves(
    curves: dict[str, PRCurve],
    path,
    title: str = "Precision vs. recall",
    dpi: float = 100,
    figsize: tuple[float, float] = (6.0, 5.0),
) -> Path:
    """Write :func:`pr_curves_figure` to ``path`` (format from its suffix; ``figsize`` inches x ``dpi``
    pixels, 600 x 500 by default) and return the path."""
    return _save(pr_curves_figure(curves, title, figsize), path, dpi)


def _iso_f1_lines(ax) -> None:
    recall = np.linspace(0.01, 1.0, 200)
    for f in ISO_F1:
        r = recall[recall > f / 2]
        ax.plot(r, f * r / (2 * r - f), color="0.85", lw=0.8, zorder=0)
        ax.annotate(f"F1={f:g}", (1.0, f / (2 - f)), fontsize=7, color="0.6", ha="right", va="bottom")


def _precision_at(curve: PRCurve, recall: np.ndarray) -> np.ndarray:
    """The curve's interpolated precision at each ``recall``: the best precision among its points
    with recall >= r (monotone in r; NaN beyond the largest recall the curve reaches)."""
    order = np.argsort(curve.recall, kind="stable")
    r, p = curve.recall[order], curve.precision[order]
    best_from = np.maximum.accumulate(p[::-1])[::-1]  # max precision over recall >= r[i]
    index = np.searchsorted(r, recall, side="left")
    out = np.full(recall.shape, np.nan)
    ok = index < len(r)
    out[ok] = best_from[index[ok]]
    return out


def seed_pr_curves_figure(
    curves: dict[str, list],
    title: str = "Precision vs. recall over seeds",
    figsize: tuple[float, float] = (6.0, 5.0),
    confidence: float = 0.95,
) -> Figure:
    """For each name, the mean over seeds of the given curves (P and R averaged at each d_th) and a
    band: the Student-t ``confidence`` interval over seeds of the interpolated precision (the best
    precision at recall >= r) at each recall that at least two seeds reach.  The legend gives the seeds' mean peak F1 with its interval."""
    from .metrics import average_curves
    from .stats import mean_interval

    if not isinstance(curves, dict) or not curves or any(not list(v) for v in curves.values()):
        raise ValueError("seed_pr_curves_figure: expected a non-empty dict {name: [PRCurve per seed]}")
    # the legend goes below the axes (a sweep's labels are long), and the figure grows by its lines
    figsize = (figsize[0], figsize[1] + 0.3 * len(curves))
    figure = Figure(figsize=figsize, layout="constrained")
    ax = figure.add_subplot()
    _iso_f1_lines(ax)
    grid = np.linspace(0.0, 1.0, 201)
    for name, per_seed in curves.items():
        per_seed = list(per_seed)
        mean = average_curves(per_seed)
        peaks = mean_interval([peak_f1(c) for c in per_seed], confidence)
        over = f"{peaks.text()}, {peaks.n} seeds" if peaks.n > 1 else f"{peaks.mean:.3f}, 1 seed"
        others = "".join(f"; {m.label} {mean_interval([m(c) for c in per_seed], confidence).text()}" for m in _others())
        label = textwrap.fill(f"{name}: peak F1 {over}{others}", 100, subsequent_indent="    ")
        (line,) = ax.plot(mean.recall, mean.precision, lw=1.8, label=label)
        if len(per_seed) > 1:
            from scipy.stats import t

            p = np.stack([_precision_at(c, grid) for c in per_seed])
            n = np.sum(~np.isnan(p), axis=0)
            ok = n >= 2  # recall reached by at least two seeds
            if ok.any():
                q, n = p[:, ok], n[ok]
                m, sd = np.nanmean(q, axis=0), np.nanstd(q, axis=0, ddof=1)
                half = t.ppf(0.5 + confidence / 2, n - 1) * sd / np.sqrt(n)
                ax.fill_between(
                    grid[ok], np.clip(m - half, 0, 1), np.clip(m + half, 0, 1), color=line.get_color(), alpha=0.2, lw=0
                )
    ax.set(xlim=(0, 1.02), ylim=(0, 1.02), xlabel="recall", ylabel="precision", title=title)
    ax.grid(alpha=0.3)
    figure.legend(loc="outside lower center", fontsize=7)
    return figure


def plot_seed_pr_curves(
    curves: dict[str, list],
    path,
    title: str = "Precision vs. recall over seeds",
    dpi: float = 100,
    figsize: tuple[float, float] = (6.0, 5.0),
) -> Path:
    """Write :func:`seed_pr_curves_figure` to ``path`` and return the path."""
    return _save(seed_pr_curves_figure(curves, title, figsize), path, dpi)


def paired_differences_figure(
    differences: dict[str, dict[int, float]],
    baseline: str,
    title: str = "Paired difference in peak F1",
    confidence: float = 0.95,
) -> Figure:
    """One row per configuration: its per-seed differences from ``baseline`` (``{name: {seed:
    difference}}``, paired on the seed) as dots, their mean and Student-t ``confidence`` interval as a
    bar, a line at zero.  A difference whose interval excludes zero is drawn filled; rows run from the
    largest mean down.  For a sweep's candidates against its default (``snn-cl collect --baseline``)."""
    from .stats import mean_interval

    if not isinstance(differences, dict) or not differences or any(not d for d in differences.values()):
        raise ValueError("paired_differences_figure: expected a non-empty dict {name: {seed: difference}}")
    summaries = {name: mean_interval(list(d.values()), confidence) for name, d in differences.items()}
    names = sorted(differences, key=lambda name: summaries[name].mean)
    figure = Figure(figsize=(7.0, 1.2 + 0.45 * len(names)), layout="constrained")
    ax = figure.add_subplot()
    ax.axvline(0.0, color="0.3", lw=0.8)
    rng = np.random.default_rng(0)  # the seeds' dots spread vertically only to stay apart
    for y, name in enumerate(names):
        values = np.asarray(list(differences[name].values()), dtype=float)
        ax.scatter(values, y + rng.uniform(-0.12, 0.12, values.size), s=10, color="0.55", zorder=2)
        summary = summaries[name]
        clear = summary.n > 1 and (summary.low > 0 or summary.high < 0)
        if summary.n > 1:
            ax.plot([summary.low, summary.high], [y, y], color="C0", lw=2.2, zorder=3)
        ax.plot(summary.mean, y, "o", ms=7, zorder=4, markeredgecolor="C0", markerfacecolor="C0" if clear else "white")
        ax.annotate(f"n = {summary.n}", (1.0, y), xycoords=("axes fraction", "data"), xytext=(4, 0),
                    textcoords="offset points", va="center", fontsize=7)  # fmt: skip
    ax.set_yticks(range(len(names)), [textwrap.fill(n, 40) for n in names], fontsize=7)
    ax.set(xlabel=f"peak F1 minus {baseline} (per seed; mean, {confidence:.0%} interval)", title=title)
    ax.grid(axis="x", alpha=0.3)
    return figure


def plot_paired_differences(
    differences: dict[str, dict[int, float]], baseline: str, path, dpi: float = 100, **kw
) -> Path:
    """Write :func:`paired_differences_figure` to ``path`` and return the path."""
    return _save(paired_differences_figure(differences, baseline, **kw), path, dpi)


def dictionary_figure(phi, channels: int, kernel: int, n: int = 32) -> Figure:
    """The first ``n`` atoms of Phi (``[channels * kernel * kernel, M]``), ON minus OFF weights per
    pixel (the sum over channels for other channel counts)."""
    atoms = phi.detach().cpu().t().reshape(-1, channels, kernel, kernel)
    img = atoms[:, -1] - atoms[:, 0] if channels == 2 else atoms.sum(1)
    n = min(n, img.shape[0])
    cols = 8
    rows = (n + cols - 1) // cols
    fig = Figure(figsize=(cols * 1.2, rows * 1.2))
    axes = fig.subplots(rows, cols)
    for k, ax in enumerate(np.atleast_1d(axes).ravel()):
        ax.axis("off")
        if k < n:
            v = float(img[k].abs().max()) or 1.0
            ax.imshow(img[k].numpy(), cmap="seismic", vmin=-v, vmax=v)
    fig.suptitle("Phi atoms (ON - OFF)")
    return fig


def _event_image(events, shape, what: str) -> np.ndarray:
    """An event frame ``[H, W]`` (signed, e.g. ON - OFF counts) or ``[C, H, W]`` (polarity channels,
    summed) as a float ``[H, W]`` image."""
    if hasattr(events, "detach"):
        events = events.detach().cpu().numpy()
    e = np.asarray(events, dtype=np.float64)
    if e.ndim == 3:
        e = np.abs(e).sum(axis=0)
    if e.shape != shape:
        raise ValueError(f"{what} must be [H, W] or [C, H, W] with H, W = {shape}, got shape {np.shape(events)}")
    return e


def _draw_attention(ax, attention: np.ndarray, boxes: np.ndarray, events, detections, title) -> object:
    height, width = attention.shape
    extent = (0, width, height, 0)
    if events is not None:
        low = float(events.min())
        top = float(np.abs(events).max()) or 1.0
        ax.imshow(events, cmap="gray", vmin=-top if low < 0 else 0.0, vmax=top, extent=extent, interpolation="nearest")
    image = ax.imshow(
        attention,
        cmap="inferno",
        vmin=0.0,
        vmax=1.0,
        extent=extent,
        interpolation="nearest",
        alpha=0.6 if events is not None else 1.0,
    )
    for x1, y1, x2, y2 in boxes:
        ax.add_patch(Rectangle((x1, y1), x2 - x1, y2 - y1, fill=False, edgecolor="lime", lw=1.2))
    if detections:
        ax.plot([d.x for d in detections], [d.y for d in detections], "+", color="cyan", ms=8, mew=1.5)
    ax.set(xlim=(0, width), ylim=(height, 0), xticks=[], yticks=[])
    if title:
        ax.set_title(title, fontsize=8)
    return image


def _is_threshold(value) -> bool:
    return isinstance(value, (int, float, np.floating)) and not isinstance(value, bool)


def _resolve_detections(what: str, detections, attention: np.ndarray):
    """``None``, a threshold d_th (detect at it) or a list of :class:`Detection` -> a list or ``None``."""
    if detections is None:
        return None
    if _is_threshold(detections):
        return detect(attention, float(detections))
    found = list(detections)
    if not all(isinstance(d, Detection) for d in found):
        raise ValueError(f"{what} must be a list of snn_cl.eval.Detection or a threshold d_th")
    return found


def attention_figure(
    attention,
    boxes=None,
    events=None,
    detections=None,
    title: str | None = None,
    figsize: tuple[float, float] = (5.0, 4.0),
) -> Figure:
    """One attention map (0..1, inferno) with its ground-truth boxes (green), optionally over the
    event frame (grey, ``[H, W]`` or ``[C, H, W]``) and with detections' centroids (cyan ``+``;
    a list of :class:`Detection`, or a threshold d_th to detect at), and a colour bar."""
    values = check_attention(attention, "attention_figure: attention")
    boxes = check_boxes(np.zeros((0, 4)) if boxes is None else boxes, "attention_figure: boxes")
    ev = None if events is None else _event_image(events, values.shape, "attention_figure: events")
    found = _resolve_detections("attention_figure: detections", detections, values)
    figure = Figure(figsize=figsize, layout="constrained")
    ax = figure.add_subplot()
    image = _draw_attention(ax, values, boxes, ev, found, title)
    figure.colorbar(image, ax=ax, shrink=0.8, label="attention")
    return figure


def montage_indices(n_maps: int, n: int) -> np.ndarray:
    """``min(n, n_maps)`` map indices spread evenly over ``0 .. n_maps - 1`` (first and last included)."""
    return np.unique(np.linspace(0, n_maps - 1, min(n, n_maps)).round().astype(np.int64))


def attention_montage_figure(
    maps, boxes_per_map, events=None, detections=None, n: int = 12, columns: int = 4, panel_width: float = 3.0
) -> Figure:
    """A grid of up to ``n`` attention maps spread evenly over the sequence, each with its boxes.

    Args:
        maps: ``[T, H, W]`` or a sequence of ``[H, W]`` attention maps.
        boxes_per_map: one ``[k, 4]`` box array per map.
        events: optional per-map event frames (``[T, H, W]`` or ``[T, C, H, W]``) drawn beneath.
        detections: optional per-map lists of :class:`Detection`, or one threshold d_th to detect at;
            their centroids are drawn.
        n: the number of panels; ``columns`` per row, each ``panel_width`` inches wide.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"attention_montage: expected n to be a positive int, got {n!r}")
    n_maps = len(maps)
    if n_maps == 0:
        raise ValueError("attention_montage: expected at least one map")
    if len(boxes_per_map) != n_maps:
        raise ValueError(
            f"attention_montage: expected one box array per map, got {len(boxes_per_map)} for {n_maps} maps"
        )
    for name, per_map in (("events", events), ("detections", detections)):
        if per_map is not None and not _is_threshold(per_map) and len(per_map) != n_maps:
            raise ValueError(f"attention_montage: expected {name} for each of the {n_maps} maps, got {len(per_map)}")
    indices = montage_indices(n_maps, int(n))
    cols = min(columns, indices.shape[0])
    rows = math.ceil(indices.shape[0] / cols)
    panels = [check_attention(maps[i], f"attention_montage: maps[{i}]") for i in indices]
    height, width = panels[0].shape
    figure = Figure(figsize=(cols * panel_width, rows * (panel_width * height / width + 0.3)), layout="constrained")
    axes = figure.subplots(rows, cols, squeeze=False)
    for ax in axes.flat[indices.shape[0] :]:
        ax.set_axis_off()
    for ax, i, values in zip(axes.flat, indices, panels):
        ev = None if events is None else _event_image(events[i], values.shape, f"attention_montage: events[{i}]")
        _draw_attention(
            ax,
            values,
            check_boxes(boxes_per_map[i], f"attention_montage: boxes_per_map[{i}]"),
            ev,
            _resolve_detections(
                f"attention_montage: detections[{i}]",
                detections if _is_threshold(detections) or detections is None else detections[i],
                values,
            ),
            f"map {i}",
        )
    return figure


def attention_montage(
    maps,
    boxes_per_map,
    path,
    events=None,
    detections=None,
    n: int = 12,
    dpi: float = 100,
    columns: int = 4,
    panel_width: float = 3.0,
) -> Path:
    """Write :func:`attention_montage_figure` to ``path`` (format from its suffix) and return the path."""
    return _save(attention_montage_figure(maps, boxes_per_map, events, detections, n, columns, panel_width), path, dpi)
