"""Optional dependencies: an import that names the extra to install when the package is missing.

``pip install snn-cl`` gives the torch modules, event I/O, binning and scoring; the rest comes with
extras (pyproject.toml): ``[oracles]`` (OpenCV: the person oracles, the DVS emulator, synthetic scenes,
the vtest-drone benchmark), ``[app]`` (the commands: Hydra, TensorBoard, matplotlib, ...), ``[nir]``
(NIR export of the inference network).  A module that needs one imports it through :func:`require`, so a
missing package ends in one line that says what to install instead of a bare ``ModuleNotFoundError``.
"""

from __future__ import annotations

import importlib

__all__ = ["MissingDependency", "require", "EXTRAS"]

#: import name -> (the package on PyPI, the extra of snn-cl that installs it)
EXTRAS = {
    "cv2": ("opencv-python-headless", "oracles"),
    "hydra": ("hydra-core", "app"),
    "omegaconf": ("hydra-core", "app"),
    "matplotlib": ("matplotlib", "app"),
    "PIL": ("pillow", "app"),
    "yaml": ("PyYAML", "app"),
    "tensorboard": ("tensorboard", "app"),
    "nir": ("nir", "nir"),
}


class MissingDependency(ImportError):
    """An optional dependency that is not installed; the message names the extra that installs it."""


def missing_message(module: str, needed_by: str) -> str:
    """One line: what needs ``module``, and the pip command that installs it."""
    package, extra = EXTRAS[module.split(".")[0]]
    return f"{needed_by} needs {package}, which is not installed: pip install 'snn-cl[{extra}]'"


def require(module: str, needed_by: str):
    """Import ``module`` (e.g. ``"cv2"``, ``"matplotlib.figure"``) or raise :class:`MissingDependency`
    naming ``needed_by`` (what the user asked for) and the extra of :data:`EXTRAS` that installs it."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        missing = getattr(exc, "name", None) or ""
        # only the optional package itself missing is ours to explain; an import error inside it is not
        if missing.split(".")[0] != module.split(".")[0]:
            raise
        raise MissingDependency(missing_message(module, needed_by)) from exc
