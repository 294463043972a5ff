"""Atomic file writes: write a fresh sibling name, then ``os.replace`` it into place; and results
of another configuration moved aside (:func:`keep_aside`) rather than overwritten.

The sibling is created by the writer itself, so it gets the umask's usual permissions; ``tempfile``'s
mkstemp / mkdtemp would make it private (0600 / 0700) and every caller would have to fix that up.
"""

from __future__ import annotations

import logging
import os
import time
import uuid
from contextlib import contextmanager
from pathlib import Path

log = logging.getLogger(__name__)


def fresh_sibling(path, suffix: str = ".tmp") -> Path:
    """An unused hidden name beside ``path`` (``.name.<pid>.<random><suffix>``) for write-then-rename."""
    path = Path(path)
    return path.parent / f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:12]}{suffix}"


@contextmanager
def atomic_path(path, suffix: str = ".tmp"):
    """Yield a fresh sibling path of ``path``; on success it replaces ``path`` in one step.

    If the block raises, ``path`` is left as it was and the sibling is removed.
    """
    tmp = fresh_sibling(path, suffix)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_json(path, document, indent: int = 1, **dumps) -> Path:
    """``document`` as JSON (with a final newline) into ``path`` in one step: a reader sees the old
    file or the new one, never a part (the experiments' ``--out`` / ``--json`` results)."""
    import json

    path = Path(path)
    text = json.dumps(document, indent=indent, **dumps) + "\n"
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return path


#: the folder, inside a run folder or a fold folder, where results of another configuration are kept
SUPERSEDED = "superseded"


def keep_aside(folder, names, key: str | None, what: str, tag: str) -> Path | None:
    """Move the files ``names`` of ``folder`` (those that exist) into ``folder/superseded/<key>/``
    with one notice line (``"<tag>: <what>; the old files are kept in <folder>"``), so that results of another
    configuration are never overwritten.  ``key``: the fingerprint the files carry (its first 12
    digits name the folder; None: the time of the first file).  Returns that folder."""
    folder = Path(folder)
    present = [n for n in names if (folder / n).exists()]
    if not present:
        return None
    if not key:
        key = time.strftime("unkeyed-%Y%m%d-%H%M%S", time.localtime((folder / present[0]).stat().st_mtime))
    target = folder / SUPERSEDED / str(key)[:12]
    target.mkdir(parents=True, exist_ok=True)
    for name in present:
        os.replace(folder / name, target / name)
    log.warning(f"{tag}: {what}; the old files are kept in {target}")
    return target
