"""QP forms of one washout problem.

* :mod:`~qpwash.forms.condensed`: the paper's Sec. 3.1, decision variable
  ``u_s`` only, matrices ``K, M, L, F, g, H, c`` (Eq. 13-16); O(N^2) memory.
* :mod:`~qpwash.forms.lifted`: vestibular error states and platform states as
  variables, dynamics as sparse equalities, limits as bounds; O(N) nonzeros.
* :mod:`~qpwash.forms.operator`: the paper's Sec. 3.2, ``LinearOperator``s for
  ``K``, ``K^T``, ``H`` (FFT) and ``M``, ``L`` (O(N)); nothing N^2 is formed.

Every form maps its solution vector back to the simulator input with
``to_inputs(x)``; the cost and the limits are then recomputed by
:func:`qpwash.trajectory.evaluate`, never taken from the QP.
"""

from __future__ import annotations

from ..problem import WashoutProblem
from .condensed import CondensedQP, condensed_form
from .lifted import LiftedQP, lifted_form
from .operator import OperatorQP, operator_form

__all__ = [
    "CondensedQP",
    "LiftedQP",
    "OperatorQP",
    "QPForm",
    "build_form",
    "condensed_form",
    "lifted_form",
    "operator_form",
]

QPForm = CondensedQP | LiftedQP | OperatorQP


def build_form(problem: WashoutProblem, form: str, *, dense: bool = False) -> QPForm:
    """Build the QP form named ``form`` (``condensed``, ``lifted`` or ``operator``)."""
    from ..errors import FormError
    from ..problem import FORMS

    if form == "condensed":
        return condensed_form(problem, dense=dense)
    if form == "lifted":
        return lifted_form(problem)
    if form == "operator":
        return operator_form(problem)
    from .._util import did_you_mean

    raise FormError(f"unknown form {form!r}{did_you_mean(form, FORMS)}")
