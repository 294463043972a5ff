"""Oracles by name: what the Hydra config's ``oracle=`` and the command line choose from.

``make_oracle(name, **params)`` builds one of :data:`ORACLES`; ``tile=...`` wraps it in a
:class:`~snn_cl.labels.tiling.TiledOracle` (``True``: default tiling; ``(columns, rows)``: that grid;
a dict: the TiledOracle arguments).  The default oracle is YOLOv3-tiny from the project's assets,
the paper's detector family (section ``wherethresh``).

========================  =====================================================================
name                      oracle
========================  =====================================================================
``yolov3-tiny``           :class:`YOLOOracle` on the asset files (``yolov3-tiny.cfg`` with the
                          mask fix, ``yolov3-tiny.weights``, ``coco.names``); YOLOOracle params
``yolo``                  :class:`YOLOOracle` on user files: ``cfg=, weights=`` or ``onnx=``
``torchvision``           :class:`TorchvisionOracle`: ``model=, weights=`` (a local state dict)
``ssdlite``               :class:`SSDLiteOracle` (the person SSDLite graph asset by default)
``hog``                   :class:`HOGOracle`
``ground-truth``          :class:`GroundTruthOracle` (synthetic sequences' exact boxes)
========================  =====================================================================
"""

from __future__ import annotations

from collections.abc import Mapping

from .base import PersonOracle

__all__ = ["ORACLES", "make_oracle", "default_oracle", "oracle_names"]

#: the name of the default oracle
DEFAULT_ORACLE = "yolov3-tiny"


def _yolov3_tiny(**params):
    from snn_cl.assets import asset_path

    from .yolo import YOLOOracle

    for given in ("cfg", "weights", "onnx", "names"):
        if given in params:
            raise ValueError(f"make_oracle('yolov3-tiny') uses the asset files; {given}= is for make_oracle('yolo')")
    return YOLOOracle(
        asset_path("yolov3-tiny.cfg"),
        asset_path("yolov3-tiny.weights"),
        names=asset_path("coco.names"),
        name="yolov3-tiny",
        **params,
    )


def _yolo(**params):
    from .yolo import YOLOOracle

    return YOLOOracle(**params)


def _torchvision(**params):
    from .torchvision_oracle import TorchvisionOracle

    return TorchvisionOracle(**params)


def _ssdlite(**params):
    from .ssdlite import SSDLiteOracle

    return SSDLiteOracle(**params)


def _hog(**params):
    from .hog import HOGOracle

    return HOGOracle(**params)


def _ground_truth(**params):
    from .ground_truth import GroundTruthOracle

    if params:
        raise ValueError(f"make_oracle('ground-truth') takes no parameters, got {sorted(params)}")
    return GroundTruthOracle()


#: oracle name -> factory(**params)
ORACLES = {
    "yolov3-tiny": _yolov3_tiny,
    "yolo": _yolo,
    "torchvision": _torchvision,
    "ssdlite": _ssdlite,
    "hog": _hog,
    "ground-truth": _ground_truth,
}


def oracle_names() -> list[str]:
    """The names :func:`make_oracle` knows."""
    return list(ORACLES)


def _tile_params(tile) -> dict | None:
    if tile is None or tile is False:
        return None
    if tile is True:
        return {}
    if isinstance(tile, Mapping):
        params = dict(tile)
        if "grid" in params:
            params["grid"] = tuple(params["grid"])
        return params
    if isinstance(tile, (list, tuple)) and len(tile) == 2:
        return {"grid": tuple(tile)}
    raise ValueError(
        f"make_oracle: tile must be None, True, (columns, rows) or a dict of TiledOracle arguments, got {tile!r}"
    )


def make_oracle(name: str, *, tile=None, **params) -> PersonOracle:
    """The oracle called ``name`` (see :data:`ORACLES`) built with ``params``, tiled when ``tile`` says so."""
    factory = ORACLES.get(name)
    if factory is None:
        raise ValueError(f"unknown oracle {name!r}; expected one of {oracle_names()}")
    try:
        oracle = factory(**params)
    except TypeError as exc:  # an unknown or missing keyword: say which oracle it was for
        raise TypeError(f"make_oracle({name!r}): {exc}") from None
    tiling = _tile_params(tile)
    if tiling is None:
        return oracle
    from .tiling import TiledOracle

    return TiledOracle(oracle, **tiling)


def default_oracle() -> PersonOracle:
    """YOLOv3-tiny on the asset files at its defaults (608 x 608 input)."""
    return make_oracle(DEFAULT_ORACLE)
