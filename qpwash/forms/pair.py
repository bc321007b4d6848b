"""A 2-DOF problem's QP form by name.

The one dispatch that :func:`qpwash.forms.build_form` and the six-DOF stacking
(:mod:`qpwash.forms.stacked`) share.
"""

from __future__ import annotations

from .._util import did_you_mean
from ..errors import FormError
from ..problem import FORMS, WashoutProblem
from .condensed import CondensedQP, condensed_form
from .lifted import LiftedQP, lifted_form
from .operator import OperatorQP, operator_form

__all__ = ["check_form", "pair_form"]


def check_form(form: str) -> None:
    """Raise :class:`~qpwash.errors.FormError` (with the closest name) unless ``form`` is a form."""
    if form not in FORMS:
        raise FormError(f"unknown form {form!r}{did_you_mean(form, FORMS)}")


def pair_form(
    problem: WashoutProblem, form: str, *, dense: bool = False
) -> CondensedQP | LiftedQP | OperatorQP:
    """The QP form named ``form`` (``condensed``, ``lifted`` or ``operator``) of a 2-DOF problem."""
    check_form(form)
    if form == "condensed":
        return condensed_form(problem, dense=dense)
    if form == "lifted":
        return lifted_form(problem)
    return operator_form(problem)
