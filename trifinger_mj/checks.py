"""Rule tables for settings: each rule names a field, a test and what is allowed, so a bad value fails where it
is set, with a message naming the field, its value and what it may be.

    check("eval.", [("episodes", positive_int, "a positive integer")], lambda name: getattr(config, name))

Values come from YAML and the command line, where `1.5`, `nan`, `true` and `abc` are all easy to type: the
tests below refuse bools where numbers are meant, floats where integers are meant, and NaN or infinity
where a finite number is meant.
"""

from __future__ import annotations

import math
from numbers import Integral, Real
from typing import Any, Callable, Sequence

Rule = tuple[str, Callable[[Any], bool], str]  # (field, test, what is allowed)


class InvalidValue(ValueError):
    """A value that a rule refused; `name` is the field as the rule table (with its prefix) names it."""

    def __init__(self, name: str, value: Any, allowed: str, message: str | None = None) -> None:
        self.name, self.value, self.allowed = name, value, allowed
        super().__init__(message or f"{name}={value!r} must be {allowed}")


def check(prefix: str, rules: Sequence[Rule], value_of: Callable[[str], Any],
          message: str | None = None) -> None:
    """Raise InvalidValue for the first rule whose test fails. Rules for one field can follow each other
    (type first, then range), so that each message says exactly what is wrong. ``message`` is a format
    with {name}, {value!r} and {allowed}; by default "{name}={value!r} must be {allowed}"."""
    for name, ok, allowed in rules:
        value = value_of(name)
        if not ok(value):
            name = prefix + name
            text = None if message is None else message.format(name=name, value=value, allowed=allowed)
            raise InvalidValue(name, value, allowed, text)


def is_bool(value: Any) -> bool:
    return isinstance(value, bool)


def is_int(value: Any) -> bool:
    """An integer, not a bool (YAML's `true` is not 1 here) nor a float such as 2.0."""
    return isinstance(value, Integral) and not isinstance(value, bool)


def positive_int(value: Any) -> bool:
    return is_int(value) and value > 0


def non_negative_int(value: Any) -> bool:
    return is_int(value) and value >= 0


def is_number(value: Any) -> bool:
    """An int or a float, not a bool; may be NaN or infinite (see is_finite)."""
    return isinstance(value, Real) and not isinstance(value, bool)


def is_finite(value: Any) -> bool:
    return is_number(value) and math.isfinite(value)


def optional(test: Callable[[Any], bool]) -> Callable[[Any], bool]:
    """None (YAML's null), or a value that passes `test`."""
    return lambda value: value is None or test(value)


def list_of(test: Callable[[Any], bool]) -> Callable[[Any], bool]:
    """A list or tuple (not a string) whose every item passes `test`."""
    return lambda value: isinstance(value, (list, tuple)) and all(test(v) for v in value)
