"""The installed package's version, from its metadata (``snn_cl.__version__``)."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("snn-cl")
except PackageNotFoundError:  # the source tree on sys.path without an install
    __version__ = "0+unknown"
