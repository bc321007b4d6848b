"""Test references that no single backend's CPU-specific path decides.

PIQP loads a different build per CPU (``qpwash.solvers.cpu``) and its path
differs between them: on one machine it ends ``optimal`` where on another it
ends ``max_iter``. So a test's reference is never "what PIQP said": it is the
first answer of several independent backends whose certificate passes at the
profile's tolerance (``status == "optimal"`` after the judge), together with
the largest certified lower bound any of them produced. A test then asserts
what the project promises: the status word for word, and the cost against
that bound (``J - lower_bound <= rel max(1, |J|)``) and against the certified
answer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import pytest
from qpwash.solvers import Backend, Status, cpu, get_backend, get_profile, register_backend

from qpwash.certificate import Certificate, certify
from qpwash.forms import lifted_form
from qpwash.pipeline import SolveOutcome, solve

REFERENCE_SOLVERS: tuple[tuple[str, str], ...] = (("piqp", "lifted"), ("clarabel", "lifted"))
"""The backends tried for a reference, in order: the first certified answer is the reference."""


def machine() -> str:
    """The CPU's instruction set and the PIQP build, for failure messages."""
    return f"CPU {cpu.instruction_set()}, PIQP build {cpu.piqp_build() or 'not loaded'}"


@dataclass(frozen=True)
class Reference:
    """The certified reference of one problem.

    Attributes
    ----------
    cost
        Cost of the first reference answer whose certificate passes.
    lower_bound
        The largest certified lower bound on the optimum among all answers tried.
    solver
        The backend that gave ``cost``.
    """

    cost: float
    lower_bound: float
    solver: str

    def assert_matches(
        self, cost: float, certificate: Certificate | None, rel: float, what: Any = ""
    ) -> None:
        """Assert that ``cost`` is within ``rel`` of the certified optimum, from above and below.

        From below: no feasible answer is cheaper than a certified lower bound.
        From above: ``cost`` exceeds the best certified lower bound (the
        reference's or the answer's own) by at most ``rel max(1, |cost|)``.
        """
        scale = max(1.0, abs(cost))
        bound = max(self.lower_bound, certificate.lower_bound if certificate is not None else -math.inf)
        assert cost - bound <= rel * scale, (what, cost, bound, self.solver, machine())
        assert self.cost - cost <= rel * scale, (what, cost, self.cost, self.solver, machine())


def certified_reference(
    problem: Any,
    accuracy: str = "high",
    solvers: tuple[tuple[str, str], ...] = REFERENCE_SOLVERS,
    *,
    rel: float | None = None,
    tried: dict[str, SolveOutcome] | None = None,
) -> Reference:
    """The reference of a scenario or problem solved from rest (:func:`qpwash.pipeline.solve`).

    The backends of ``solvers`` are tried in order at ``accuracy`` until one is
    ``optimal`` (its certificate passes at the profile's tolerance); if none is
    and ``rel`` (the tolerance the test compares at) admits a looser profile,
    they are tried again at each looser profile whose tolerance is at most
    ``rel`` (an answer certified at 1e-6 is a reference for a comparison at
    1e-6). The test fails if none is certified. ``tried``, if given, receives
    every outcome by solver name (the last one of each).
    """
    eps = get_profile(accuracy).eps_abs
    profiles = [
        accuracy,
        *(p for p in ("high", "mid", "low") if eps < get_profile(p).eps_abs <= (rel or 0.0)),
    ]
    bounds, statuses = [], []
    for profile in profiles:
        for name, form in solvers:
            outcome = solve(problem, name, form, profile)
            if tried is not None:
                tried[name] = outcome
            statuses.append(f"{name} {profile}: {outcome.status} ({outcome.message})")
            if outcome.certificate is not None:
                bounds.append(outcome.certificate.lower_bound)
            if outcome.status == "optimal":
                assert outcome.trajectory is not None
                return Reference(outcome.trajectory.cost, max(bounds), f"{name} ({profile})")
    pytest.fail(f"no reference backend certified an answer ({machine()}): {'; '.join(statuses)}")


def certified_window(
    window: Any, accuracy: str = "high", *, rel: float | None = None
) -> tuple[Certificate, Reference]:
    """The reference of a receding-horizon window: the lifted form by the reference backends, certified.

    A window (a start state, terminal rows) is judged by
    :func:`qpwash.certificate.certify` directly; an answer is the reference when
    the backend says ``optimal`` and the certificate passes at the profile's
    tolerance. Looser profiles up to ``rel`` are tried as in :func:`certified_reference`.
    """
    eps = get_profile(accuracy).eps_abs
    profiles = [
        accuracy,
        *(p for p in ("high", "mid", "low") if eps < get_profile(p).eps_abs <= (rel or 0.0)),
    ]
    qp: Any = lifted_form(window)
    bounds, statuses = [], []
    for profile in profiles:
        tol = get_profile(profile).eps_abs
        for name, _ in REFERENCE_SOLVERS:
            result: Any = get_backend(name).solve(qp, get_profile(profile))  # type: ignore[misc]
            if result.x is None:
                statuses.append(f"{name} {profile}: {result.status}, no answer")
                continue
            lam = qp.limit_multipliers(result.y, result.z, result.z_box)
            cert = certify(window, qp.to_inputs(result.x), lam)
            bounds.append(cert.lower_bound)
            statuses.append(
                f"{name} {profile}: {result.status}, certificate {cert.failures(tol) or 'passes'}"
            )
            if result.status is Status.OPTIMAL and cert.passes(tol):
                return cert, Reference(cert.cost, max(bounds), f"{name} ({profile})")
    pytest.fail(f"no reference backend certified the window ({machine()}): {'; '.join(statuses)}")


def _first_optimal(qp: Any, profile: Any, **_: Any) -> Any:
    """Solve ``qp`` with the reference backends in turn; the first ``optimal`` answer (else the last)."""
    result = None
    for name, _form in REFERENCE_SOLVERS:
        result = get_backend(name).solve(qp, profile)  # type: ignore[misc]
        result.extras["reference_solver"] = name
        if result.status is Status.OPTIMAL:
            break
    return result


REFERENCE_BACKEND = Backend(
    name="reference",
    family="test",
    forms=("lifted",),
    installed=True,
    version="",
    install="",
    solve=_first_optimal,
    description="tests: the first optimal answer of the reference backends, window by window",
)


def certified_closed_loop(scenario: Any, settings: Any, accuracy: str = "high") -> Any:
    """The reference receding horizon: every window solved by the first reference backend that is optimal.

    It is a reference only when no window fell back and every window's answer
    passed its certificate (``certified_steps == steps``): one uncertified window
    changes the states every later window starts from.
    """
    from qpwash.mpc import run_mpc

    register_backend(REFERENCE_BACKEND)
    result = run_mpc(scenario, REFERENCE_BACKEND.name, "lifted", accuracy, settings, offline=False)
    certified = result.extras.get("certified_steps")
    if result.fallbacks or certified != result.steps:
        pytest.fail(
            f"the reference backends certified {certified} of {result.steps} windows, "
            f"{result.fallbacks} fell back ({machine()})"
        )
    return result
