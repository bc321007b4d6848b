"""Checks of single grid values; each failure is a one-line :class:`GridError` naming the key."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from .._util import did_you_mean
from ..errors import InputError

__all__ = ["GridError", "check_keys", "fail", "integer", "nonempty_list", "positive", "string"]


class GridError(InputError):
    """Invalid grid file or grid value."""


def fail(where: str, message: str) -> GridError:
    """``GridError("where: message")``."""
    return GridError(f"{where}: {message}")


def check_keys(table: Mapping[str, Any], allowed: tuple[str, ...], where: str) -> None:
    """Reject a key of ``table`` that is not in ``allowed``, suggesting the closest."""
    for key in table:
        if key not in allowed:
            raise fail(where, f"unknown key {key!r}{did_you_mean(key, allowed)}")


def string(value: Any, where: str) -> str:
    """A non-empty string."""
    if not isinstance(value, str) or not value.strip():
        raise fail(where, f"expected a non-empty string, got {value!r}")
    return value


def nonempty_list(value: Any, where: str, *, allow_scalar: bool = False) -> list[Any]:
    """A non-empty list (a scalar becomes a list of one when ``allow_scalar``)."""
    if allow_scalar and not isinstance(value, list):
        value = [value]
    if not isinstance(value, list) or not value:
        raise fail(where, f"expected a non-empty list, got {value!r}")
    return value


def positive(value: Any, where: str, *, allow_zero: bool = False) -> float:
    """A finite number > 0 (>= 0 when ``allow_zero``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise fail(where, f"expected a number, got {type(value).__name__} {value!r}")
    number = float(value)
    if not math.isfinite(number) or number < 0 or (number == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise fail(where, f"expected a finite number {bound}, got {value!r}")
    return number


def integer(value: Any, where: str, minimum: int) -> int:
    """An integer >= ``minimum`` (a float with an integer value is accepted)."""
    if isinstance(value, float) and value.is_integer() and math.isfinite(value):
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise fail(where, f"expected an integer, got {type(value).__name__} {value!r}")
    if value < minimum:
        raise fail(where, f"expected an integer >= {minimum}, got {value}")
    return value
