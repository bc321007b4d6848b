"""Exceptions raised by qpwash.

Every error that a user can cause derives from :class:`QpwashError` and also
from the matching builtin (``ValueError``, ``FileNotFoundError``, ``KeyError``),
so callers may catch either. Messages say what was expected, what was received
and where (file, line or key); the CLI prints them as one line.
"""

from __future__ import annotations

__all__ = [
    "FormError",
    "InputError",
    "ModelError",
    "QpwashError",
    "RideError",
    "ScenarioError",
    "SolverError",
    "SolverNotFound",
]


class QpwashError(Exception):
    """Base class of all qpwash errors."""


class InputError(QpwashError, ValueError):
    """Invalid user input (a value, a file, a key)."""


class ScenarioError(InputError):
    """Invalid scenario file or scenario value."""


class RideError(InputError):
    """Invalid ride (input trajectory) data."""


class ModelError(InputError):
    """Invalid vestibular-model or simulator parameter."""


class FormError(InputError):
    """Unknown problem form, or a form a backend does not accept."""


class SolverNotFound(QpwashError, KeyError):
    """Unknown or not-installed solver backend."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class SolverError(QpwashError, RuntimeError):
    """A backend failed in a way that is not a status (e.g. it raised)."""
