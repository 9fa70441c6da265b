"""Declarative constraints of the options: what each field accepts, and the one validator.

Every field declares what it accepts, in one line: ``name: type = option(default, Constraint)``
(:class:`Number`, :class:`Integer`, :class:`Boolean`, :class:`Choice`, :class:`Text`,
:class:`Nested`), and a class may declare relations between its fields (``_relations``, e.g.
:class:`Smaller`). One validator, :func:`validate`, walks them; each constraint also names values it
refuses (:meth:`Constraint.invalid`), from which the tests generate a bad value for every field.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError, unknown_option

# ---------------------------------------------------------------------------------------------
# constraints


class Constraint:
    """What one field accepts.

    :meth:`check` raises :class:`ConfigError` naming the field; :meth:`invalid` lists values that
    must be refused (boundaries and wrong types), for tests.
    """

    def check(self, name: str, value) -> None:
        raise NotImplementedError

    def invalid(self) -> tuple:
        raise NotImplementedError


def _fmt(x: float) -> str:
    return f"{x:g}"


@dataclass(frozen=True)
class Number(Constraint):
    """A finite real number (not a bool or a string) within ``[low, high]`` (an end open if
    ``low_open``/``high_open``; None: unbounded); also None if ``optional``."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    optional: bool = False

    def _range(self) -> str:
        lo, hi = self.low, self.high
        if lo is not None and hi is not None:
            return (
                f"lie in {'(' if self.low_open else '['}{_fmt(lo)}, "
                f"{_fmt(hi)}{')' if self.high_open else ']'}"
            )
        if lo is not None:
            return (
                "be positive"
                if lo == 0 and self.low_open
                else f"be {'>' if self.low_open else '>='} {_fmt(lo)}"
            )
        return f"be {'<' if self.high_open else '<='} {_fmt(hi)}"

    def check(self, name, value):
        if value is None and self.optional:
            return
        # a string or a bool is no number here, even when float() would convert it: the option
        # would keep its non-numeric value and fail far from here
        if isinstance(value, (bool, str)) or not isinstance(value, numbers.Real):
            raise ConfigError(f"{name} must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{name} must be finite, got {value}")
        lo, hi = self.low, self.high
        if (lo is not None and (value <= lo if self.low_open else value < lo)) or (
            hi is not None and (value >= hi if self.high_open else value > hi)
        ):
            raise ConfigError(f"{name} must {self._range()}, got {value}")

    def invalid(self):
        bad = ["1", True, float("nan"), float("inf"), -float("inf"), [1.0]]
        if not self.optional:
            bad.append(None)
        if self.low is not None:
            bad.append(self.low if self.low_open else math.nextafter(self.low, -math.inf))
        if self.high is not None:
            bad.append(self.high if self.high_open else math.nextafter(self.high, math.inf))
        return tuple(bad)


@dataclass(frozen=True)
class Integer(Constraint):
    """An integer (not a bool, not a float) in ``[low, high]`` (None: unbounded above); also None
    if ``optional``, and the string ``"auto"`` if ``auto`` (the consumer chooses the count)."""

    low: int = 1
    high: int | None = None
    optional: bool = False
    auto: bool = False

    def check(self, name, value):
        if value is None and self.optional:
            return
        if self.auto and isinstance(value, str) and value == "auto":
            return
        what = {1: "a positive integer", 0: "a non-negative integer"}.get(
            self.low, f"an integer >= {self.low}"
        )
        if (
            not isinstance(value, numbers.Integral)
            or isinstance(value, (bool, np.bool_))
            or value < self.low
        ):
            alt = " or None" if self.optional else ""
            alt += ' or "auto"' if self.auto else ""
            raise ConfigError(f"{name} must be {what}{alt}, got {value!r}")
        if self.high is not None and value > self.high:
            raise ConfigError(f"{name} must be at most {self.high}, got {value}")

    def invalid(self):
        bad = [self.low - 1, self.low + 0.5, float(self.low + 1), str(self.low + 1), True]
        if self.auto:
            bad += ["Auto", "auto "]
        if not self.optional:
            bad.append(None)
        if self.high is not None:
            bad.append(self.high + 1)
        return tuple(bad)


@dataclass(frozen=True)
class Boolean(Constraint):
    """True or False (numpy's too), not 0/1 or a string."""

    def check(self, name, value):
        if not isinstance(value, (bool, np.bool_)):
            raise ConfigError(f"{name} must be true or false, got {value!r}")

    def invalid(self):
        return (1, 0, "true", None)


@dataclass(frozen=True)
class Choice(Constraint):
    """One of a set of names (``values``: a tuple, or a function giving it, read when checking)."""

    values: tuple | Callable[[], tuple]

    def _values(self) -> tuple:
        return tuple(self.values() if callable(self.values) else self.values)

    def check(self, name, value):
        values = self._values()
        if not isinstance(value, str) or value not in values:
            raise unknown_option(name, value, values)

    def invalid(self):
        return ("no_such_name", "", None, 3)


@dataclass(frozen=True)
class Text(Constraint):
    """A string (non-empty unless ``empty``) that is ``what`` (for the message); also None if
    ``optional``."""

    what: str = "a string"
    empty: bool = False
    optional: bool = False

    def check(self, name, value):
        if value is None and self.optional:
            return
        if not isinstance(value, str) or (not value and not self.empty):
            raise ConfigError(
                f"{name} must be {self.what}{' or None' if self.optional else ''}, got {value!r}"
            )

    def invalid(self):
        bad = [3, b"bytes", ["a"]]
        if not self.empty:
            bad.append("")
        if not self.optional:
            bad.append(None)
        return tuple(bad)


@dataclass(frozen=True)
class Nested(Constraint):
    """An instance of another config dataclass, itself valid (:func:`validate`). With ``qualify``
    its fields are named ``name.field`` in messages (``joint.base_step``), else bare (``d_min``)."""

    cls: type
    qualify: bool = False

    def check(self, name, value):
        if not isinstance(value, self.cls):
            raise ConfigError(f"{name} must be a {self.cls.__name__}, got {type(value).__name__}")
        validate(value, prefix=f"{name}." if self.qualify else "")

    def invalid(self):
        return (None, {}, "default")


@dataclass(frozen=True)
class Smaller:
    """A relation of two fields of a class: ``a < b``."""

    a: str
    b: str

    def check(self, obj, prefix: str = "") -> None:
        va, vb = float(getattr(obj, self.a)), float(getattr(obj, self.b))
        if not va < vb:
            raise ConfigError(
                f"{prefix}{self.a} ({va}) must be smaller than {prefix}{self.b} ({vb})"
            )


def option(
    default=dataclasses.MISSING, check: Constraint | None = None, *, factory=None, label=None,
    omit_default: bool = False,
):  # fmt: skip
    """A dataclass field with its constraint: ``d_min: float = option(0.6, Number(low=0))``.

    ``factory`` stands for a mutable default (``option(check=Nested(X), factory=X)``); ``label``
    is the field's name in messages when the bare name would be unclear (``robot radius``);
    ``omit_default``: :func:`optcover.config.options.to_dict` leaves the field out while it holds
    its default (an option added later, so that plans made without it stay unchanged).
    """
    if check is None:
        raise TypeError("option() needs a constraint")
    metadata = {"constraint": check, "label": label}
    if omit_default:
        metadata["omit_default"] = True
    if factory is not None:
        return field(default_factory=factory, metadata=metadata)
    return field(default=default, metadata=metadata)


def constraints(cls) -> dict:
    """``{field name: Constraint}`` of a config dataclass (None for a field declared without)."""
    return {f.name: f.metadata.get("constraint") for f in dataclasses.fields(cls)}


def validate(obj, prefix: str = "") -> None:
    """Raise :class:`ConfigError` naming the first field of ``obj`` (a config dataclass, nested
    ones included) that breaks its constraint, then the first broken relation. ``prefix`` is put
    before every field's name in messages."""
    for f in dataclasses.fields(obj):
        constraint = f.metadata.get("constraint")
        if constraint is not None:
            constraint.check(prefix + (f.metadata.get("label") or f.name), getattr(obj, f.name))
    for relation in getattr(type(obj), "_relations", ()):
        relation.check(obj, prefix)
