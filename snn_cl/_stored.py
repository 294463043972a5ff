"""Reading back what a run wrote, without running what a file may hold.

A run folder or a cache may be written by someone else (a shared folder, a downloaded run, a
crafted file), so nothing read back may execute code: arrays are read with ``np.load(...,
allow_pickle=False)``, JSON as JSON, and torch state files -- a learner's ``checkpoint.pt``, a CNN
baseline's ``cnn.pt`` -- with torch's restricted unpickler (``torch.load(..., weights_only=True)``:
tensors, numbers, strings, lists, dicts; no other class, no function call).

A torch state file written by :func:`write_torch_state` is the zip archive ``torch.save`` writes,
plus one JSON member (:data:`HEADER_MEMBER`) holding what the file was made by (the fingerprint of
its run).  :func:`read_torch_header` reads that member with :mod:`zipfile` alone, so a file of
another run is recognised and set aside before anything in it is unpickled; :func:`load_torch_state`
checks every member's CRC-32 (a flipped byte is refused, not loaded) and the fingerprint, then
unpickles with ``weights_only=True``.  ``torch.load`` reads such a file as any other (the extra
member is ignored).  Each failure is a :class:`StoredFileError` naming the file and the problem.
"""

from __future__ import annotations

import json
import pickle
import zipfile
from pathlib import Path

__all__ = [
    "HEADER_MEMBER",
    "StoredFileError",
    "OtherRunError",
    "write_torch_state",
    "read_torch_header",
    "load_torch_state",
    "read_json_object",
]

#: the JSON member added to a torch state file (below the archive's top folder)
HEADER_MEMBER = "snn_cl.json"


class StoredFileError(ValueError):
    """A stored file that cannot be used: missing, damaged, foreign, or holding code."""

    def __init__(self, path, problem: str):
        self.path, self.problem = Path(path), problem
        super().__init__(f"{path}: {problem}")

    def __reduce__(self):  # picklable: a worker process's error reaches its parent whole
        return (type(self), (self.path, self.problem))


class OtherRunError(StoredFileError):
    """A readable stored file made by another run (another configuration, code or data)."""


def write_torch_state(path, state: dict, header: dict) -> Path:
    """``torch.save(state, path)`` and ``header`` (JSON) as the archive's :data:`HEADER_MEMBER`.

    Not atomic by itself: write into :func:`snn_cl._atomic.atomic_path`'s sibling."""
    import io

    import torch

    path = Path(path)
    buffer = io.BytesIO()  # written by Python at the end: a full disk is an OSError naming the file
    torch.save(state, buffer)
    with zipfile.ZipFile(buffer, "a") as archive:
        top = archive.namelist()[0].split("/", 1)[0]
        archive.writestr(f"{top}/{HEADER_MEMBER}", json.dumps(header, sort_keys=True, default=str))
    with open(path, "wb") as out:
        out.write(buffer.getbuffer())
    return path


def _archive(path: Path) -> zipfile.ZipFile:
    if not path.is_file():
        raise StoredFileError(path, "no such file")
    if path.stat().st_size == 0:
        raise StoredFileError(path, "empty file")
    try:
        return zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise StoredFileError(path, f"not a torch state archive (truncated or foreign: {exc})") from None


def read_torch_header(path) -> dict:
    """The :data:`HEADER_MEMBER` of a torch state file, read without unpickling anything; ``{}`` for
    a torch archive without one (written by ``torch.save`` alone).  Raises :class:`StoredFileError`."""
    path = Path(path)
    with _archive(path) as archive:
        names = archive.namelist()
        member = next((n for n in names if n.split("/", 1)[-1] == HEADER_MEMBER), None)
        if not any(n.split("/", 1)[-1] == "data.pkl" for n in names):
            raise StoredFileError(path, "not a torch state archive (no data.pkl)")
        if member is None:
            return {}
        try:
            header = json.loads(archive.read(member))
        except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
            raise StoredFileError(path, f"damaged header ({exc})") from None
    if not isinstance(header, dict):
        raise StoredFileError(path, f"damaged header (a {type(header).__name__}, not an object)")
    return header


def load_torch_state(path, *, fingerprint: str | None = None) -> tuple[dict, dict]:
    """``(state, header)`` of a torch state file, refused unless it is whole and harmless.

    In order, each refusal a :class:`StoredFileError` naming the file: not a readable archive; a
    header of another run (``fingerprint`` given and different: :class:`OtherRunError`, raised
    before anything is unpickled); a member whose CRC-32 does not match (a damaged byte); a pickle
    that needs anything beyond tensors and plain containers (torch's ``weights_only=True``); a
    state that is not a dict."""
    import torch

    path = Path(path)
    header = read_torch_header(path)
    if fingerprint is not None and header.get("fingerprint") != fingerprint:
        made = "carries no fingerprint" if "fingerprint" not in header else "was made by another run"
        raise OtherRunError(path, f"{made} (another configuration, code or data)")
    with _archive(path) as archive:
        try:
            bad = archive.testzip()
        except (zipfile.BadZipFile, OSError, ValueError, EOFError, RuntimeError) as exc:
            bad = f"? ({exc})"
        if bad is not None:
            raise StoredFileError(path, f"damaged (member {bad} fails its CRC-32 check)")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch's UnpicklingError for code, RuntimeError for a broken archive, ...
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if isinstance(exc, pickle.UnpicklingError):
            raise StoredFileError(
                path, f"holds more than tensors and numbers, refused unread ({first[:160]})"
            ) from None
        raise StoredFileError(path, f"unreadable ({type(exc).__name__}: {first[:160]})") from None
    if not isinstance(state, dict):
        raise StoredFileError(path, f"holds a {type(state).__name__}, not a state dict")
    return state, header


def read_json_object(path, required=()) -> dict:
    """A JSON file holding an object with the ``required`` keys; :class:`StoredFileError` otherwise."""
    path = Path(path)
    try:
        value = json.loads(path.read_text())
    except FileNotFoundError:
        raise StoredFileError(path, "no such file") from None
    except (OSError, ValueError) as exc:
        raise StoredFileError(path, f"not readable as JSON ({type(exc).__name__}: {str(exc)[:120]})") from None
    if not isinstance(value, dict):
        raise StoredFileError(path, f"holds a JSON {type(value).__name__}, not an object")
    missing = [k for k in required if k not in value]
    if missing:
        raise StoredFileError(path, f"lacks {', '.join(missing)}")
    return value
