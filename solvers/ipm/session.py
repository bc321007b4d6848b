r"""One pair's receding-horizon windows solved by the interior point, kept across the windows.

A receding horizon solves a window of the same length at every control step:
the same model, weights and limits; only the start (the vestibular and the
platform state) and the ride over the window move. :class:`WindowSession`
keeps what depends on the structure alone, once per window length: the stage
model of the Riccati recursion (:func:`.riccati.stage_model`) and the graded
limits. Per window it builds :class:`WindowForm` (``c`` and the constant by
the compensated state-space recursion, O(n): no FFT, no Markov parameters),
and starts the interior point from the previous plan shifted, pulled inside.

Graded limits (no widening)
---------------------------
Row sample ``k`` of a window (``k = 0`` the input applied now) is solved within
``lim (1 - g k)`` (:attr:`.structure.Stages.grade`, :data:`GRADE_STEP`): the
limits grow tighter along the window and are never wider than the window's
own (with ``K`` inputs applied per step, ``lim (1 - g max(k - K + 1, 0))``: the
rows applied before the next window are held to the limits themselves,
:func:`grade`). The previous window's plan satisfied its row ``k + 1`` within
``lim (1 - g (k + 1))``; shifted, that row is row ``k`` of the next window, so
the shifted plan is inside every row by ``g lim`` (the zeros appended after a
terminal condition leave the platform at rest where the plan left it, inside
by the same margin) except the new terminal rows, which the braking blend of
:func:`.start.shifted_start` moves inside. A window whose plan brakes at
exactly a limit (no interior at the limits themselves) therefore still has a
strictly feasible start: the previous plan's, strictly inside by
construction. A warm window that stalls or cycles (:data:`WARM_MAX_ITER`) is
solved again from a braking start, and only where there is none from the
phase-one LP's (O(n^2): 1 window of 401 on the pitch-surge ride at H = 1 s, 0
of 6001 on the 60 s random ride at H = 2 s); with no start at all the window is
refused (``error``) and the caller falls back. No limit is widened.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qpwash.forms.operator import OperatorData, sensation_error

from . import gen_gradient
from .loop import Result, Settings, solve
from .riccati import StageModel, stage_model
from .structure import Stages

__all__ = ["GRADE_STEP", "WindowForm", "WindowSession", "grade"]

FloatArray = NDArray[np.float64]

GRADE_STEP = 2e-7
"""Relative tightening added per row sample along a window (``g``): the margin the shift leaves.

Twice :data:`.start.THIN` ``eps`` at the mid profile (``eps = 1e-6``), the smallest margin the
interior point accepts as a start. At H = 2 s and 100 Hz the last row of a window is solved
within ``1 - 4e-5`` of its limit; the row applied now within the limit itself.
"""


WARM_MAX_ITER = 30
"""Iterations a window started from the shifted plan may take before it is solved again from cold.

Cold and warm windows of the 60 s random ride at H = 2 s take 9 to 17 iterations; a warm start that
stalls or cycles (2 of 301 windows of the pitch-surge ride at H = 1 s ran to 200) is cut here.
"""


def grade(n: int, terminal: bool, step: float = GRADE_STEP, every: int = 1) -> FloatArray:
    """The graded tightening ``g max(k - K + 1, 0)`` of the row samples ``k = 0 .. n - 1 (+ terminal)``.

    ``K = every``, the inputs applied per step: rows ``0 .. K - 1`` (applied before the next
    window) are solved within the limits themselves, so that what is emitted is not held tighter
    than the offline problem (with a grade ``g k`` a window longer than a 4 s builtin at K = 10
    gave J_mpc 6.6e-6 above the offline optimum, at K = 1 1.8e-7); the later rows grow ``g``
    tighter per sample. The previous plan shifted by ``K`` is inside every row by at least ``g``.
    Capped below 1/2.
    """
    k = np.arange(n + int(terminal), dtype=float)
    return np.minimum(step * np.maximum(k - (every - 1), 0.0), 0.5)


@dataclass(frozen=True, eq=False, kw_only=True)
class WindowForm(OperatorData):
    """A window's operator form as the interior point reads it, built in O(n) (no FFT buffer).

    The data of :class:`qpwash.forms.operator.OperatorData` without the operators: ``c`` and
    ``constant`` come from the compensated state-space recursion (:func:`window_form`), ``lim``
    the window's limits (before grading).
    """


def window_form(problem: Any, state_space: tuple[FloatArray, ...] | None = None) -> WindowForm:
    """The :class:`WindowForm` of a window (:meth:`qpwash.problem.WashoutProblem.window`).

    ``c`` is the gradient at ``u = 0`` and ``constant`` the cost there, ``sum Q e^2`` with
    ``e = f - K u_a`` the sensation error of the ride from the window's vestibular state, both by
    the compensated recursion (:func:`qpwash.forms.operator.state_space_gradient`'s).
    ``state_space``: the model's ``(A, B, C, D)`` as C-contiguous arrays, when the caller keeps them
    (the compiled kernels and the stage model are looked up by them).
    """
    model = problem.model
    n = problem.n
    if state_space is None:
        matrices = (model.A, model.B, model.C, model.D)
        state_space = tuple(np.ascontiguousarray(M, dtype=float) for M in matrices)
    A, B, C, D = state_space
    u_a = np.array(problem.u_a, dtype=float, order="C").reshape(n, 2)
    x0 = None if problem.x0 is None else np.array(problem.x0, dtype=float)
    Q = np.array(problem.Q, dtype=float)
    R = np.array(problem.R, dtype=float)
    zero = np.zeros((n, 2))
    e = sensation_error((A, B, C, D), zero, u_a, x0)
    form = WindowForm(
        c=np.empty(0),
        constant=float(np.sum(e * e @ Q)),
        lim=problem.limit_vector(),
        Q=Q,
        R=R,
        u_a=u_a,
        n_samples=n,
        dt=float(problem.dt),
        state_space=(A, B, C, D),
        p0=None if problem.p0 is None else np.array(problem.p0, dtype=float),
        terminal=bool(problem.terminal),
        x0=x0,
    )
    c = np.empty((n, 2))
    gen_gradient.gradient(form, zero, c)
    object.__setattr__(form, "c", c.reshape(-1))
    return form


class WindowSession:
    """The interior point on one pair's windows: the structure kept, each window from the shifted plan.

    Parameters
    ----------
    settings
        The interior point's settings (tolerance, time limit, Riccati segment).
    step
        The graded tightening per row sample (:data:`GRADE_STEP`).
    every
        The inputs applied per control step (``K``): the rows left ungraded (:func:`grade`).
    """

    def __init__(self, settings: Settings, step: float = GRADE_STEP, every: int = 1) -> None:
        if not (0.0 <= step < 1e-3 and math.isfinite(step)):
            raise ValueError(f"step must be in [0, 1e-3), got {step}")
        if isinstance(every, bool) or not isinstance(every, int) or every < 1:
            raise ValueError(f"every must be an integer >= 1, got {every!r}")
        self.every = every
        self.settings = settings
        self._warm_settings = dataclasses.replace(settings, max_iter=min(settings.max_iter, WARM_MAX_ITER))
        self.step = step
        self.retries = 0
        self.phase_one = 0
        self._models: dict[Any, StageModel] = {}
        self._grades: dict[tuple[int, bool], FloatArray] = {}
        self._arrays: dict[int, tuple[Any, tuple[FloatArray, ...]]] = {}
        self.setups = 0
        self.updates = 0

    def form(self, problem: Any) -> WindowForm:
        """The window's :class:`WindowForm`, on the model's arrays kept by the session."""
        model = problem.model
        kept = self._arrays.get(id(model))
        if kept is None or kept[0] is not model:  # one entry per model (a coupled window's pairs)
            arrays = tuple(np.ascontiguousarray(M, dtype=float) for M in (model.A, model.B, model.C, model.D))
            kept = self._arrays[id(model)] = (model, arrays)
        return window_form(problem, kept[1])

    def stages(self, form: Any) -> Stages:
        """The stage structure of a window, its limits graded (:func:`grade`)."""
        key = (int(form.n_samples), bool(form.terminal))
        g = self._grades.get(key)
        if g is None:
            g = self._grades[key] = grade(*key, self.step, self.every)
        return Stages.of_pair(form, g)

    def solve(self, form: Any, shifted: FloatArray | None = None) -> Result:
        """Solve a window; ``shifted`` the previous plan shifted (n, 2), tried as the start."""
        stages = self.stages(form)
        key = (stages.rows, stages.kept, id(form.state_space[0]))
        model = self._models.get(key)
        if model is None:
            model = self._models[key] = stage_model(stages)
            self.setups += 1
        else:
            self.updates += 1
        if shifted is None:
            return solve(stages, self.settings, model=model, phase_one=False)
        warm = solve(stages, self._warm_settings, initial=shifted, model=model, phase_one=False)
        if warm.status == "optimal" or (not warm.warm_start and warm.status != "error"):
            return warm
        # The warm start stalled or cycled: again from a braking start, and where there is none
        # (the braking inputs are outside the window's rows) from the phase-one LP's, O(n^2): the
        # pitch-surge ride at H = 1 s (4 s, mid) had one such window of 401, the 60 s random ride
        # at H = 2 s none. A shifted plan too thin to start from (its terminal row a rounding error
        # inside: the random-attitude ride, d_max = 3.7 cm) with no braking start either went
        # through the braking starts already: straight to the phase-one LP (94 windows of 2501
        # there at H = 0.5 s fell back before).
        self.retries += 1
        tries = [warm]
        if warm.warm_start:
            tries.append(solve(stages, self.settings, model=model, phase_one=False))
        if tries[-1].status == "error":
            self.phase_one += 1
            tries.append(solve(stages, self.settings, model=model, phase_one=True))
        done = [r for r in tries if r.status == "optimal"]
        out = done[0] if done else next((r for r in tries if r.status != "error"), tries[-1])
        out.iterations = sum(r.iterations for r in tries)
        out.solve_time_s = sum(r.solve_time_s for r in tries)
        return out
