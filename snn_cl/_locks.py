"""One writer at a time: a lock file per run folder and per cache entry.

:class:`FolderLock` holds an exclusive ``flock`` on a small file (``.snn_cl.lock`` in a run folder,
``.<entry>.lock`` beside a cache entry) and writes into it who holds it: the process id, the host,
the command line and when it started.  The kernel releases the lock when the process ends in any way
(kill -9 included), so a lock is never stale: the file of a dead holder is taken over at once; a
holder that ends normally removes the file.  A
second process either waits for the holder (a cache entry: it then finds the entry built) or is
refused (a run folder: :class:`FolderBusyError`, whose message names the holder).
"""

from __future__ import annotations

import json
import logging
import os
import socket
import sys
import time
from pathlib import Path

log = logging.getLogger(__name__)

__all__ = ["FolderLock", "FolderBusyError", "LOCK_NAME", "process_alive"]

#: the lock file of a run folder
LOCK_NAME = ".snn_cl.lock"


class FolderBusyError(RuntimeError):
    """Another process holds the lock; ``holder`` is what it wrote (pid, host, command, since)."""

    def __init__(self, what: str, path: Path, holder: dict):
        self.path, self.holder = Path(path), holder
        since = holder.get("since")
        when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(since)) if isinstance(since, (int, float)) else "?"
        super().__init__(
            f"{what} is in use by another process: pid {holder.get('pid', '?')} on {holder.get('host', '?')} "
            f"since {when} ({holder.get('command', '?')}); wait for it to end or use another folder"
        )


def process_alive(pid: int) -> bool:
    """Whether a process of this id exists on this machine."""
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True
    return True


#: lock files this process holds -> how many FolderLocks hold each (a lock taken again is shared)
_HELD: dict[str, int] = {}


class FolderLock:
    """An exclusive lock held through the file ``path``; a context manager.

    ``wait=False``: a lock held by another process raises :class:`FolderBusyError` (``what`` names
    the folder in its message); ``wait=True``: block until it is free, after one notice on stderr.
    Where the file system has no ``flock``, no lock is taken; where the lock file cannot be written
    (a read-only folder) the ``OSError`` is raised, unless ``required=False`` (a read-only cache
    can still be read: then no lock is taken either).
    """

    def __init__(self, path, what: str | None = None, *, wait: bool = False, required: bool = True):
        self.path, self.what, self.wait, self.required = Path(path), what or str(Path(path).parent), wait, required
        self._file = None

    def _holder(self) -> dict:
        try:
            value = json.loads(self.path.read_text() or "{}")
        except (OSError, ValueError):
            return {}
        return value if isinstance(value, dict) else {}

    def acquire(self) -> FolderLock:
        key = str(self.path.resolve())
        if _HELD.get(key):  # this process holds it already (the app, then the protocol it runs)
            _HELD[key] += 1
            self._shared = key
            return self
        while True:
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                handle = open(self.path, "a+")
            except OSError:
                if self.required:
                    raise
                return self
            locked = self._lock(handle)
            if locked is None:  # no flock on this file system: go on unlocked
                handle.close()
                return self
            # the holder before us removes the file as it lets go: locked, but on a file no longer
            # at the path, we start again on the new one (so two processes never both hold it)
            try:
                same = os.fstat(handle.fileno()).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            handle.close()
        me = {"pid": os.getpid(), "host": socket.gethostname(), "command": " ".join(sys.argv), "since": time.time()}
        handle.seek(0)
        handle.truncate()
        handle.write(json.dumps(me))
        handle.flush()
        self._file = handle
        _HELD[key] = 1
        return self

    def _lock(self, handle) -> bool | None:
        """Lock ``handle`` (waiting, or refusing with FolderBusyError); None where flock does not work."""
        import fcntl

        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            holder = self._holder()
            if not self.wait:
                handle.close()
                raise FolderBusyError(self.what, self.path, holder) from None
            log.warning(
                f"{self.what}: waiting for pid {holder.get('pid', '?')} on {holder.get('host', '?')}, "
                "which is writing it"
            )
            fcntl.flock(handle, fcntl.LOCK_EX)
            return True
        except OSError:
            return None

    def release(self) -> None:
        shared = getattr(self, "_shared", None)
        if shared is not None:
            _HELD[shared] -= 1
            self._shared = None
            return
        if self._file is not None:
            import fcntl

            _HELD.pop(str(self.path.resolve()), None)
            try:
                self.path.unlink()  # while still locked: a waiter then sees its file gone and retries
            except OSError:
                pass
            fcntl.flock(self._file, fcntl.LOCK_UN)
            self._file.close()
            self._file = None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
