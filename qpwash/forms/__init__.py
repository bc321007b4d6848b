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

from typing import Any

from ..problem import WashoutProblem
from .condensed import CondensedQP, condensed_form
from .lifted import LiftedQP, lifted_form
from .operator import OperatorQP, operator_form
from .pair import check_form, pair_form
from .stacked import stacked_form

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

from ..sixdof import SixDofProblem

QPForm = CondensedQP | LiftedQP | OperatorQP


def build_form(problem: WashoutProblem | SixDofProblem, form: str, *, dense: bool = False) -> Any:
    """Build the QP form named ``form`` (``condensed``, ``lifted`` or ``operator``).

    A six-DOF problem gives a :class:`~qpwash.forms.stacked.StackedQP` of the
    pairs' forms of that kind.
    """
    if isinstance(problem, WashoutProblem):
        return pair_form(problem, form, dense=dense)
    check_form(form)
    return stacked_form(problem, form, dense=dense)
