"""Shared pytest fixtures (keep small)."""
from __future__ import annotations

import os
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def assets_dir() -> Path:
    """The folder of real assets (``SNN_CL_ASSETS``, default ``/work/shared/data``); skips if absent."""
    root = Path(os.environ.get("SNN_CL_ASSETS", "/work/shared/data"))
    if not root.is_dir():
        pytest.skip(f"asset folder {root} is missing (set SNN_CL_ASSETS)")
    return root


@pytest.fixture(scope="session")
def davis346_path(assets_dir) -> Path:
    """The real DAVIS346 recording ``davis346_street.aedat4``, checksum-verified (skips when missing)."""
    from snn_cl.assets import AssetError, asset_path

    try:
        return asset_path("davis346_street.aedat4", download=False)
    except AssetError as exc:
        pytest.skip(str(exc))
