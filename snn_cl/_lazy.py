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


def lazy_dir(table: dict, namespace: dict):
    """A module ``__dir__`` (lazy_loader's convention) that lists the lazy public names of ``table``
    beside what the module already holds, so ``dir(package)`` and tab completion show the API before
    anything was imported."""

    def __dir__():
        public = namespace.get("__all__", table)
        return sorted(set(public) | set(table) | {n for n in namespace if n.startswith("__")})

    return __dir__
