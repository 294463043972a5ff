"""Atomic file writes: write a sibling temp file, then ``os.replace`` it into place."""
from __future__ import annotations

import os
import uuid
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path):
    """Yield a fresh temp path beside ``path``; on success it replaces ``path`` in one step.

    The temp file is created by the writer (so it gets the normal umask permissions, unlike
    ``tempfile``'s private 0600 files) and is removed if the write fails.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:12]}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
