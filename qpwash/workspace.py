"""Coupled workspace limits of a six-DOF platform: hexapod legs and the Eclipse-II cylinder.

A coupled limit reads, at every sample ``k``,

.. math::
    lo_k \\le F_k\\, q(k) \\le hi_k, \\qquad q = (x, y, z, \\phi, \\theta, \\psi),

on the platform pose ``q`` (:data:`qpwash.hexapod.POSE_NAMES`). Two kinds exist:

* **hexapod legs** (:mod:`qpwash.hexapod`): the six leg lengths linearised
  about a pose ``q_0`` (the neutral pose, or per sample the previous solution
  for a sequential QP), ``l_min <= l(q_0) + J(q_0) (q - q_0) <= l_max``;
* **the cylinder** of the Eclipse-II's x-y workspace (the paper: "described as
  a cylinder"), as an inscribed regular polygon, ``|x cos a_i + y sin a_i| <=
  r cos(pi / n)``.

The pose is made of the pairs' platform quantities (:mod:`qpwash.sixdof`):
``x, theta`` are the pitch-surge pair's ``d, theta``; ``y`` and ``-phi`` the
roll-sway pair's (mirrored); ``z, psi`` the yaw-heave pair's. A coupled limit
ties the pairs together within each sample, so every pair it touches becomes
a variable and the six-DOF QP is no longer a sum of independent QPs: the
condensed, lifted and operator forms carry the rows (:mod:`qpwash.forms.stacked`,
:mod:`qpwash.forms.coupled_rows`), and ``fftcg`` solves them in one interior
point over the pairs (:mod:`qpwash.solvers.ipm`: one stage structure of the coupled pairs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .hexapod import HexapodGeometry, LegReport, cylinder_rows, exact_leg_report

__all__ = [
    "POSE_SOURCE",
    "CouplingRows",
    "coupling_rows",
    "exact_legs",
    "pose_of_pairs",
    "stack_rows",
    "trust_rows",
]

FloatArray = NDArray[np.float64]

POSE_SOURCE: tuple[tuple[str, int, float], ...] = (
    ("pitch-surge", 4, 1.0),  # x = d of pitch-surge
    ("roll-sway", 4, 1.0),  # y = d of roll-sway
    ("yaw-heave", 4, 1.0),  # z = d of yaw-heave
    ("roll-sway", 2, -1.0),  # phi = -theta of the mirrored roll-sway pair
    ("pitch-surge", 2, 1.0),  # theta
    ("yaw-heave", 2, 1.0),  # psi = theta of yaw-heave
)
"""For each pose coordinate: (pair, column of the pair's 2-DOF limit quantities ``theta_dot, a_x,
theta, v, d``, sign)."""


@dataclass(frozen=True, eq=False)
class CouplingRows:
    """Coupled limits ``lo <= F q(k) <= hi`` on the pose, at every sample.

    Attributes
    ----------
    F
        Rows on the pose, (m, 6) (the same at every sample) or (n, m, 6).
    lo, hi
        Bounds, (m,) or (n, m); ``lo < hi``.
    labels
        One name per row (``leg 1`` .. ``leg 6``, ``cylinder 1`` ..).
    """

    F: FloatArray
    lo: FloatArray
    hi: FloatArray
    labels: tuple[str, ...]

    def __post_init__(self) -> None:
        F = np.asarray(self.F, dtype=float)
        m = F.shape[-2]
        if F.shape[-1] != 6 or F.ndim not in (2, 3) or len(self.labels) != m:
            raise ValueError(f"coupling rows need F of shape (m, 6) or (n, m, 6) and m labels, got {F.shape}")
        lo, hi = np.asarray(self.lo, dtype=float), np.asarray(self.hi, dtype=float)
        if lo.shape != F.shape[:-1] or hi.shape != F.shape[:-1] or not np.all(lo < hi):
            raise ValueError("coupling bounds must match F's rows and have lo < hi")
        for name, value in (("F", F), ("lo", lo), ("hi", hi)):
            object.__setattr__(self, name, value)

    @property
    def m(self) -> int:
        """Rows per sample."""
        return int(self.F.shape[-2])

    def at(self, n: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``F`` (n, m, 6), ``lo``, ``hi`` (n, m) for ``n`` samples."""
        if self.F.ndim == 3:
            if self.F.shape[0] != n:
                raise ValueError(f"per-sample coupling rows are for {self.F.shape[0]} samples, not {n}")
            return self.F, self.lo, self.hi
        return (
            np.broadcast_to(self.F, (n, *self.F.shape)),
            np.broadcast_to(self.lo, (n, self.m)),
            np.broadcast_to(self.hi, (n, self.m)),
        )

    @property
    def read(self) -> NDArray[np.bool_]:
        """Which pose coordinates (6,) the rows read."""
        return np.any(self.F.reshape(-1, 6) != 0.0, axis=0)

    @property
    def pairs(self) -> tuple[str, ...]:
        """The pairs whose quantities the rows read."""
        used = self.read
        return tuple(dict.fromkeys(POSE_SOURCE[j][0] for j in range(6) if used[j]))

    def half_width(self, n: int) -> FloatArray:
        """``(hi - lo) / 2`` per sample and row (n, m): the scale of a relative excess."""
        _, lo, hi = self.at(n)
        return 0.5 * (hi - lo)

    def excess_rel(self, pose: FloatArray) -> float:
        """Largest excess of ``F q`` over its bounds, relative to the half width (>= 0)."""
        F, lo, hi = self.at(pose.shape[0])
        values = np.einsum("nij,nj->ni", F, pose)
        excess = np.maximum(values - hi, lo - values) / self.half_width(pose.shape[0])
        return float(max(np.max(excess, initial=0.0), 0.0))

    def complementarity(self, pose: FloatArray, lam: FloatArray) -> float:
        """``sum lam^+ (hi - F q) + lam^- (F q - lo)`` over samples and rows."""
        F, lo, hi = self.at(pose.shape[0])
        values = np.einsum("nij,nj->ni", F, pose)
        return float(np.sum(np.maximum(lam, 0.0) * (hi - values) + np.maximum(-lam, 0.0) * (values - lo)))

    def pose_adjoint(self, lam: FloatArray) -> FloatArray:
        """``F^T lam`` per sample (n, 6): the multipliers' share on each pose coordinate."""
        F, _, _ = self.at(lam.shape[0])
        return np.einsum("nij,ni->nj", F, lam)


def coupling_rows(
    hexapod: HexapodGeometry | None = None,
    *,
    pose0: FloatArray | None = None,
    cylinder_radius: float | None = None,
    sides: int = 16,
) -> CouplingRows | None:
    """The coupled limits of a hexapod (linearised about ``pose0``) and/or a cylinder polygon.

    Parameters
    ----------
    hexapod
        Leg geometry, or ``None``.
    pose0
        Linearisation pose (6,) or per sample (n, 6); ``None``: neutral.
    cylinder_radius
        Radius [m] of the x-y cylinder, or ``None``.
    sides
        Sides of the inscribed polygon (even: each row is a pair of opposite faces).
    """
    blocks: list[tuple[FloatArray, FloatArray, FloatArray, list[str]]] = []
    per_sample = pose0 is not None and np.asarray(pose0).ndim == 2
    if hexapod is not None:
        rows = hexapod.stroke_rows(np.zeros(6) if pose0 is None else np.asarray(pose0, dtype=float))
        blocks.append((rows.F, rows.lower, rows.upper, [f"leg {i + 1}" for i in range(6)]))
    if cylinder_radius is not None:
        F2, g = cylinder_rows(cylinder_radius, sides, inner=True, symmetric=True)
        F = np.zeros((F2.shape[0], 6))
        F[:, :2] = F2
        blocks.append((F, -g, g, [f"cylinder {i + 1}" for i in range(F.shape[0])]))
    if not blocks:
        return None
    if per_sample:
        n = np.asarray(pose0).shape[0]
        blocks = [
            (
                np.broadcast_to(F, (n, *F.shape[-2:])),
                np.broadcast_to(lo, (n, lo.shape[-1])),
                np.broadcast_to(hi, (n, hi.shape[-1])),
                labels,
            )
            for F, lo, hi, labels in blocks
        ]
    axis = -2
    return CouplingRows(
        F=np.concatenate([b[0] for b in blocks], axis=axis),
        lo=np.concatenate([b[1] for b in blocks], axis=-1),
        hi=np.concatenate([b[2] for b in blocks], axis=-1),
        labels=tuple(label for b in blocks for label in b[3]),
    )


def pose_of_pairs(pairs: tuple[str, ...], quantities: list[FloatArray], n: int) -> FloatArray:
    """The pose (n, 6) from the pairs' limit quantities (each (n, 5): theta_dot, a, theta, v, d)."""
    pose = np.zeros((n, 6))
    for j, (pair, column, sign) in enumerate(POSE_SOURCE):
        if pair in pairs:
            pose[:, j] = sign * quantities[pairs.index(pair)][:n, column]
    return pose


def exact_legs(hexapod: HexapodGeometry, pose: FloatArray) -> LegReport:
    """The exact (nonlinear) leg lengths of a pose trajectory against the strokes."""
    return exact_leg_report(hexapod, pose)


def trust_rows(
    centre: FloatArray, delta: float | FloatArray, radius: float, used: NDArray[np.bool_]
) -> CouplingRows:
    """Trust-region rows ``|q_j(k) - c_j(k)| <= delta_k`` (translations) or ``delta_k / radius`` (angles).

    Parameters
    ----------
    centre
        The pose (n, 6) the region is centred on.
    delta
        Half width [m] on a translation, one for every sample or one per sample (n,);
        an angle gets ``delta / radius`` [rad], the rotation that moves a platform
        joint by ``delta``.
    radius
        Platform joint radius [m].
    used
        Which pose coordinates (6,) get a row (those the other coupling rows read).
    """
    centre = np.asarray(centre, dtype=float)
    given = np.asarray(delta, dtype=float)
    if given.ndim and given.shape != centre.shape[:1]:
        raise ValueError(
            f"a trust region needs one delta or one per sample, {centre.shape[:1]}, got {given.shape}"
        )
    widths = np.broadcast_to(given, centre.shape[:1])
    wrong = np.flatnonzero(~(np.isfinite(widths) & (widths > 0.0)))
    if wrong.size or not radius > 0.0:
        if given.ndim == 0:
            bad = repr(float(given))
        elif wrong.size:
            bad = f"{float(widths[wrong[0]])!r} at sample {wrong[0]} ({wrong.size} of {widths.size} samples)"
        else:
            bad = f"per sample in [{float(widths.min())!r}, {float(widths.max())!r}]"
        raise ValueError(
            f"a trust region needs delta > 0 (finite) and radius > 0, got delta {bad}, radius {radius!r}"
        )
    cols = np.flatnonzero(used)
    half = widths[:, None] * np.where(cols < 3, 1.0, 1.0 / radius)[None, :]
    F = np.zeros((cols.size, 6))
    F[np.arange(cols.size), cols] = 1.0
    values = centre[:, cols]
    return CouplingRows(
        F=np.broadcast_to(F, (centre.shape[0], *F.shape)),
        lo=values - half,
        hi=values + half,
        labels=tuple(f"trust {name}" for name in np.array(["x", "y", "z", "phi", "theta", "psi"])[cols]),
    )


def stack_rows(first: CouplingRows, second: CouplingRows, n: int) -> CouplingRows:
    """The rows of ``first`` then ``second``, per sample (n samples)."""
    F1, lo1, hi1 = first.at(n)
    F2, lo2, hi2 = second.at(n)
    return CouplingRows(
        F=np.concatenate([F1, F2], axis=1),
        lo=np.concatenate([lo1, lo2], axis=1),
        hi=np.concatenate([hi1, hi2], axis=1),
        labels=first.labels + second.labels,
    )
