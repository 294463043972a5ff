"""Declarative parameter constraints, checked once at the boundary (after scikit-learn's
``utils/_param_validation.py``).

A dataclass of settings declares each field's constraint beside its default, in the field's metadata
(:func:`constrained`: ``lr: float = constrained(5e-6, Interval(float, 0.0, 1.0))``); :func:`validate_fields`
checks every field against its own in ``__post_init__`` and raises ``ValueError`` with a message that
says what was expected (:func:`validate` does the same against a table ``{field: constraint}``).  The main job (:mod:`snn_cl.app`) checks its config keys against the *same*
constraint objects before any work, naming the key instead of the field, so no value the library
would refuse gets past the app.  The core code behind the boundary stays free of defensive checks.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from numbers import Integral, Real

__all__ = [
    "Constraint",
    "Interval",
    "Options",
    "NoneOr",
    "IntList",
    "Check",
    "constrained",
    "field_constraints",
    "validate",
    "validate_fields",
    "check_value",
]


class Constraint:
    """A rule a value must follow: :meth:`accepts` and an ``expected`` phrase for messages."""

    expected = "a valid value"

    def accepts(self, value) -> bool:  # pragma: no cover - abstract
        raise NotImplementedError


def _is_int(value) -> bool:
    return isinstance(value, Integral) and not isinstance(value, bool)


def _is_real(value) -> bool:
    return isinstance(value, Real) and not isinstance(value, bool)


@dataclass(frozen=True)
class Interval(Constraint):
    """A number of ``kind`` (``int`` or ``float``; ints are accepted as floats) in an interval.

    ``low`` / ``high``: bounds or None; ``closed``: ``"both"``, ``"left"``, ``"right"`` or
    ``"neither"``.  Floats must be finite.
    """

    kind: type
    low: float | None = None
    high: float | None = None
    closed: str = "both"

    def accepts(self, value) -> bool:
        if self.kind is int:
            if not _is_int(value):
                return False
        elif not (_is_real(value) and math.isfinite(float(value))):
            return False
        left, right = self.closed in ("both", "left"), self.closed in ("both", "right")
        if self.low is not None and not (value >= self.low if left else value > self.low):
            return False
        if self.high is not None and not (value <= self.high if right else value < self.high):
            return False
        return True

    @property
    def expected(self) -> str:
        what = "an integer" if self.kind is int else "a finite number"
        lo = None if self.low is None else f"{'>=' if self.closed in ('both', 'left') else '>'} {self.low}"
        hi = None if self.high is None else f"{'<=' if self.closed in ('both', 'right') else '<'} {self.high}"
        if lo and hi and self.closed == "both":
            return f"{what} in [{self.low}, {self.high}]"
        return " ".join([what, " and ".join(p for p in (lo, hi) if p)]).strip()


@dataclass(frozen=True)
class Options(Constraint):
    """One of a fixed set of values (compared with ``==``; ``True`` is not ``1``)."""

    values: tuple

    def accepts(self, value) -> bool:
        return any(value == v and isinstance(value, bool) == isinstance(v, bool) for v in self.values)

    @property
    def expected(self) -> str:
        return "one of " + ", ".join(repr(v) for v in self.values)


@dataclass(frozen=True)
class NoneOr(Constraint):
    """None, or a value that ``inner`` accepts."""

    inner: Constraint

    def accepts(self, value) -> bool:
        return value is None or self.inner.accepts(value)

    @property
    def expected(self) -> str:
        return f"null or {self.inner.expected}"


@dataclass(frozen=True)
class IntList(Constraint):
    """A non-empty list (or tuple) of integers, each ``>= low``; ``length`` fixes its length."""

    low: int = 0
    length: int | None = None

    def accepts(self, value) -> bool:
        try:
            items = list(value)
        except TypeError:
            return False
        if isinstance(value, (str, bytes)) or not items:
            return False
        if self.length is not None and len(items) != self.length:
            return False
        return all(_is_int(v) and v >= self.low for v in items)

    @property
    def expected(self) -> str:
        size = "a non-empty list" if self.length is None else f"a list of {self.length}"
        return f"{size} of integers >= {self.low}"


@dataclass(frozen=True)
class Check(Constraint):
    """A value that ``test`` accepts (returns true, without raising); ``expected`` says what that is."""

    test: object
    expected: str = "a valid value"

    def accepts(self, value) -> bool:
        try:
            return bool(self.test(value))
        except (TypeError, ValueError):
            return False


def check_value(name: str, value, constraint: Constraint) -> None:
    """Raise ``ValueError("<name>: expected <...>, got <value>")`` unless ``constraint`` accepts ``value``."""
    if not constraint.accepts(value):
        raise ValueError(f"{name}: expected {constraint.expected}, got {value!r}")


def validate(obj, table: dict, prefix: str | None = None) -> None:
    """Check each field of ``obj`` named in ``table`` (``{field: Constraint}``); messages start with
    ``<prefix>.<field>`` (default prefix: the class name)."""
    prefix = type(obj).__name__ if prefix is None else prefix
    for name, constraint in table.items():
        check_value(f"{prefix}.{name}", getattr(obj, name), constraint)


def constrained(default=dataclasses.MISSING, constraint: Constraint | None = None, **metadata):
    """A dataclass field whose value must follow ``constraint`` (checked by :func:`validate_fields`).

    ``default`` may be a zero-argument callable given as ``default_factory=``; the other keywords
    go into the field's metadata beside ``constraint`` (e.g. the config key the field is set by)."""
    factory = metadata.pop("default_factory", dataclasses.MISSING)
    return dataclasses.field(default=default, default_factory=factory, metadata={"constraint": constraint, **metadata})


@functools.cache
def _field_constraints(cls) -> dict:
    return {
        f.name: f.metadata["constraint"] for f in dataclasses.fields(cls) if f.metadata.get("constraint") is not None
    }


def field_constraints(cls) -> dict:
    """``{field: Constraint}`` of the dataclass ``cls`` (or an instance): the fields declared with
    :func:`constrained` and a constraint."""
    return dict(_field_constraints(cls if isinstance(cls, type) else type(cls)))


def validate_fields(obj, prefix: str | None = None) -> None:
    """Check each field of the dataclass instance ``obj`` against the constraint in its metadata."""
    validate(obj, _field_constraints(type(obj)), prefix)
