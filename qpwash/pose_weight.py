r"""A stage-wise weight on the platform pose: the legs' curvature in a sequential QP.

The exact hexapod problem bounds the leg lengths ``l_min <= l_i(q_k) <= l_max``,
nonlinear in the pose ``q_k`` (:mod:`qpwash.hexapod`). Its Lagrangian is
``J(u) + sum_k sum_i lambda_{k,i} l_i(q_k) + const`` with signed multipliers
(positive where the upper stroke is active), and since the pose is linear in
the input (the pairs' kinematic running sums), its Hessian is the washout
cost's plus, at every sample, ``S_k^T (sum_i lambda_{k,i} \nabla^2 l_i(q_k)) S_k``
with ``S_k`` the map from the input to ``q_k``. A sequential QP that carries
this term (the QP's cost plus

.. math::
    \tfrac12 \sum_k (q_k - \bar q_k)^T W_k (q_k - \bar q_k)

about the linearisation pose ``\bar q``) converges like Newton's method near
a solution; one that ignores it, like the plain re-linearisation of
:mod:`qpwash.sqp` before issue 24, only as fast as the cost's own curvature
pins the pose.

**Convexified.** ``sum_i lambda_i \nabla^2 l_i`` is not positive semidefinite
in general: a lower stroke limit is a concave constraint (``-l_i`` is concave
in the translation: ``lambda_i < 0`` there), and a leg's length is not convex
in the angles. :func:`leg_curvature` keeps its positive semidefinite part, by
the eigen-decomposition of each sample's 6 x 6 matrix with its negative
eigenvalues set to zero, in the coordinates where an angle is measured by the
arc it moves a platform joint through (angle times the joint radius ``r_p``,
metres throughout; the projection depends on the units, and these are the
sequential QP's step units). The QP stays convex, and its cost is the exact
Lagrangian's wherever that is convex. What is removed is real curvature: a
lower leg's negative curvature along its sphere ``|v_i| = l_min`` is the room
the tangent plane does not see, so with it removed the sequential QP
converges linearly, not quadratically (``docs/hexapod.md`` §4 has the rates).
``convexify=False`` keeps the exact Hessian (``PoseWeight.convex`` false):
the QP may then be nonconvex, which some backends solve to a KKT point and
others do not, and no certified lower bound holds for it.

:class:`PoseWeight` is the weight's data: ``W`` (n, 6, 6) and the centre
``\bar q`` (n, 6). It is the QP's, never the judged cost's: the reported ``J``
stays the washout cost; the certificate of the QP a backend solved adds it
(:func:`qpwash.sixdof.certify6`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .hexapod import HexapodGeometry

__all__ = ["PoseWeight", "leg_curvature"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class PoseWeight:
    """The QP's term ``1/2 sum_k (q_k - centre_k)^T W_k (q_k - centre_k)`` on the pose.

    Attributes
    ----------
    W
        Symmetric positive semidefinite weights (n, 6, 6) in :data:`qpwash.hexapod.POSE_NAMES`
        order [J/m^2 on translations, J/(m rad) mixed, J/rad^2 on angles].
    centre
        The pose (n, 6) the term is centred on (the linearisation pose) [m, rad].
    clipped
        How much of the curvature was not positive semidefinite: the largest
        negative eigenvalue (removed, when ``convex``) over the largest
        eigenvalue in magnitude, in [0, 1] (0: none; joint-radius units,
        :func:`leg_curvature`).
    convex
        Whether ``W`` is positive semidefinite at every sample (checked); false
        for the exact, unconvexified curvature (``W`` symmetric only).
    metric
        The diagonal (6,) of the pose's step units, positive: ``W`` measured in
        them is ``W_k / sqrt(metric_i metric_j)``, and a backend that regularises
        a nonconvex weight adds ``delta * diag(metric)`` (``delta`` times the
        identity in those units). :func:`leg_curvature`'s joint-radius units:
        1 on the translations, ``r_p^2`` [m^2/rad^2] on the angles. ``None``
        (the default): all ones.
    """

    W: FloatArray
    centre: FloatArray
    clipped: float = 0.0
    convex: bool = True
    metric: FloatArray | None = None

    def __post_init__(self) -> None:
        W = np.ascontiguousarray(self.W, dtype=float)
        centre = np.ascontiguousarray(self.centre, dtype=float)
        if W.ndim != 3 or W.shape[1:] != (6, 6) or centre.shape != (W.shape[0], 6):
            raise ValueError(
                f"a pose weight needs W (n, 6, 6) and a centre (n, 6), got {W.shape} and {centre.shape}"
            )
        if not (np.all(np.isfinite(W)) and np.all(np.isfinite(centre))):
            raise ValueError("a pose weight must be finite")
        if not np.array_equal(W, np.transpose(W, (0, 2, 1))):
            raise ValueError("a pose weight must be symmetric at every sample")
        scale = float(np.max(np.abs(W), initial=0.0))
        if self.convex and scale > 0.0 and float(np.min(np.linalg.eigvalsh(W))) < -1e-12 * scale:
            raise ValueError("a pose weight must be positive semidefinite at every sample")
        metric = np.ones(6) if self.metric is None else np.array(self.metric, dtype=float)
        if metric.shape != (6,) or not np.all(np.isfinite(metric) & (metric > 0.0)):
            raise ValueError(f"a pose weight's metric must be 6 positive numbers, got {metric}")
        W.setflags(write=False)
        centre.setflags(write=False)
        metric.setflags(write=False)
        object.__setattr__(self, "W", W)
        object.__setattr__(self, "centre", centre)
        object.__setattr__(self, "metric", metric)

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.W.shape[0])

    def value(self, pose: FloatArray) -> float:
        """``1/2 sum_k (q_k - centre_k)^T W_k (q_k - centre_k)`` of a pose (n, 6)."""
        d = np.asarray(pose, dtype=float) - self.centre
        return 0.5 * float(np.einsum("ni,nij,nj->", d, self.W, d))

    def gradient(self, pose: FloatArray) -> FloatArray:
        """``W_k (q_k - centre_k)`` (n, 6): the term's gradient with respect to the pose."""
        d = np.asarray(pose, dtype=float) - self.centre
        return np.einsum("nij,nj->ni", self.W, d)


def _joint_radius_scale(hexapod: HexapodGeometry) -> FloatArray:
    """The pose's coordinates in joint-radius units: 1 on the translations, ``1 / r_p`` on the angles."""
    scale = np.ones(6)
    scale[3:] = 1.0 / hexapod.platform_radius  # an angle as the arc a joint moves through [m]
    return scale


def leg_curvature(
    hexapod: HexapodGeometry, pose: FloatArray, lam: FloatArray, *, convexify: bool = True
) -> PoseWeight:
    """The convexified Lagrangian Hessian of the legs at ``pose``, as a :class:`PoseWeight` centred there.

    Parameters
    ----------
    hexapod
        The legs' geometry.
    pose
        The linearisation pose (n, 6) [m, rad].
    lam
        The legs' signed multipliers (n, 6) (positive where ``l_max`` is
        active) from the QP solved about the previous pose.
    convexify
        Keep the positive semidefinite part (the default); ``False``: the exact
        Hessian, indefinite in general (module docstring).

    Returns
    -------
    PoseWeight
        ``W_k``: the positive semidefinite part of ``sum_i lam_{k,i} Hess l_i(q_k)``
        in joint-radius units (module docstring), or all of it; its ``metric`` those units.
    """
    pose = np.asarray(pose, dtype=float)
    lam = np.asarray(lam, dtype=float)
    if lam.shape != pose.shape:
        raise ValueError(f"the legs' multipliers must have the pose's shape {pose.shape}, got {lam.shape}")
    H = hexapod.leg_hessian(pose, lam)
    scale = _joint_radius_scale(hexapod)
    Hs = H * scale[:, None] * scale[None, :]
    values, vectors = np.linalg.eigh(Hs)
    top = float(np.max(np.abs(values), initial=0.0))
    low = float(np.min(values, initial=0.0))
    kept = np.maximum(values, 0.0) if convexify else values
    Ws = np.einsum("nij,nj,nkj->nik", vectors, kept, vectors)
    W = Ws / scale[:, None] / scale[None, :]
    W = 0.5 * (W + np.transpose(W, (0, 2, 1)))
    clipped = -low / top if top > 0.0 else 0.0
    return PoseWeight(
        W=W, centre=pose.copy(), clipped=float(clipped), convex=convexify, metric=1.0 / scale**2
    )
