"""Atomic file writes: write a fresh sibling name, then ``os.replace`` it into place.

The sibling is created by the writer itself, so it gets the umask's usual permissions; ``tempfile``'s
mkstemp / mkdtemp would make it private (0600 / 0700) and every caller would have to fix that up.
"""

from __future__ import annotations

import os
import uuid
from contextlib import contextmanager
from pathlib import Path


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
