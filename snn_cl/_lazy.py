"""Lazy public names for the subpackages: ``import snn_cl.data`` stays cheap, names load on first use."""

from __future__ import annotations

import importlib


def lazy_getattr(package: str, table: dict, namespace: dict, moved: dict | None = None):
    """A module ``__getattr__`` that imports ``table[name]`` (a submodule of ``package``) on first use
    and caches the value in ``namespace`` (the package's ``globals()``).  ``moved`` maps a name that
    left the package to where it is now: asking for it says so (it is not imported from there: a
    lower package must not import a higher one)."""

    def __getattr__(name):
        module = table.get(name)
        if module is None:
            if moved and name in moved:
                raise AttributeError(f"module {package!r} has no attribute {name!r}: it moved to {moved[name]}")
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f".{module}", package), name)
        namespace[name] = value
        return value

    return __getattr__
