r"""A stage-wise weight on the pose in the interior point's cost: the legs' curvature of a sequential QP.

A hexapod's sequential QP (:mod:`qpwash.sqp`) adds to the QP's cost

.. math:: \tfrac12 \sum_k (q_k - \bar q_k)^T W_k (q_k - \bar q_k)

on the pose ``q_k`` the coupled rows read (:mod:`qpwash.pose_weight`). Each pose
coordinate is a signed ``theta`` or ``d`` of one pair, a state of the Riccati
recursion (:attr:`.structure.Stages.weight_columns`: the coupled rows' pose
block), so the term is a stage cost on those states: ``W_k`` adds to the stage
state weight of stage ``k`` beside the coupled rows' barrier weights (the
Riccati recursion is unchanged), and its gradient ``S^T W (q - \bar q)`` to
the objective's gradient. The pose and that adjoint come from the row sweeps
(:mod:`.gen_rows`) of a pattern whose coupled rows are the pose coordinates
themselves (``F = I``): the same compensated running sums as every row, and
no copy of them.

``W_0`` meets no variable (the pose at the first stage is the start): it is
left out of the Newton matrix and the gradient, and counted in the value.

**Inertia correction.** A nonconvex weight (the exact legs' curvature,
``PoseWeight.convex`` false) can make the Newton matrix indefinite; the
Riccati recursion then meets a pivot that is not positive definite
(:class:`.riccati.Indefinite`). The interior point (:mod:`.newton`) then adds
``delta M`` to every ``W_k`` in the Newton matrix only, ``M`` the weight's
metric (:attr:`.structure.Stages.pose_metric`: ``delta`` times the identity
in joint-radius units), never to the gradient or the value: the step changes,
the QP and its KKT points do not. :attr:`PoseCost.spectrum` gives the scale
``delta`` is measured in and the ``delta`` that makes every ``W_k + delta M``
positive semidefinite (enough: the rest of the Newton matrix is positive
definite).
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import NDArray

from . import gen_rows
from .gen_rows import RowPattern
from .riccati import Weights
from .structure import Stages

__all__ = ["PoseCost"]

FloatArray = NDArray[np.float64]


class PoseCost:
    """A structure's pose weight (:attr:`.structure.Stages.pose_W`): value, gradient, Newton weights.

    Parameters
    ----------
    stages
        A structure with a pose weight (``stages.pose_W`` not ``None``).
    """

    def __init__(self, stages: Stages) -> None:
        if stages.pose_W is None or stages.pose_centre is None:
            raise ValueError("the stage structure has no pose weight")
        self.stages = stages
        self.W, self.centre = stages.pose_W, stages.pose_centre
        pose = stages.rows.pose
        n_pose = len(pose)
        self.pattern = RowPattern(n_pairs=len(stages.pairs), pose=pose, per_sample=False, terminal=False)
        self.k = gen_rows.kernels(self.pattern)
        self.F = np.zeros((1, n_pose, 6))
        for a, (j, _, _, _) in enumerate(pose):
            self.F[0, a, j] = 1.0
        self.span = np.zeros((len(stages.pairs), 2), dtype=np.int64)
        self.cols = np.zeros((0, 4), dtype=np.int64)
        # The pose at the first stage: each coordinate's pair start (theta or d).
        self.q0 = np.array([sign * stages.p0[p, 0 if q == 2 else 2] for _, p, q, sign in pose])
        # The stage state weight's pose block: entry (a, b), a <= b, in weight_columns' order.
        block = [(a, b) for a in range(n_pose) for b in range(a, n_pose)]
        self.first = len(stages.weight_columns) - len(block)
        self.block = np.array(block, dtype=np.int64).reshape(-1, 2)
        self.signs = np.array([pose[a][3] * pose[b][3] for a, b in block])
        metric = stages.pose_metric
        self.metric = np.ones(n_pose) if metric is None else np.asarray(metric, dtype=float)
        # The diagonal entries of the pose block (a == b: sign^2 = 1), for delta * M.
        self.diagonal = np.array([i for i, (a, b) in enumerate(block) if a == b], dtype=np.int64)

    @property
    def convex(self) -> bool:
        """Whether every ``W_k`` (``k >= 1``) is positive semidefinite, to 1e-12 of the top eigenvalue."""
        top, need = self.spectrum
        return need <= 1e-12 * top

    @functools.cached_property
    def spectrum(self) -> tuple[float, float]:
        """``(top, need)`` of ``W_1 .. W_{n-1}`` in the metric's units (``M^{-1/2} W_k M^{-1/2}``).

        ``top``: the largest eigenvalue in magnitude (the unit of the inertia correction's
        ``delta``); ``need``: the most negative eigenvalue, negated (0 when every ``W_k`` is
        positive semidefinite), the ``delta`` at which every ``W_k + delta M`` is.
        """
        root = 1.0 / np.sqrt(self.metric)
        values = np.linalg.eigvalsh(self.W[1:] * root[:, None] * root[None, :])
        top = float(np.max(np.abs(values), initial=0.0))
        return top, max(0.0, -float(np.min(values, initial=0.0)))

    def pose(self, u: FloatArray, direction: bool = False) -> FloatArray:
        """The pose (n, n_pose) at ``u`` (``direction``: of a direction, from a zero start)."""
        out = np.empty((u.shape[0], len(self.q0)))
        p0 = np.zeros_like(self.stages.p0) if direction else self.stages.p0
        self.k.values(np.ascontiguousarray(u), self.stages.dt, p0, self.span, self.cols, self.F, out)
        out[0] = 0.0 if direction else self.q0
        return out

    def add_gradient(self, u: FloatArray, g: FloatArray) -> float:
        """``g += S^T W (q - qbar)`` at ``u``, in place; returns the term's value."""
        d = self.pose(u)
        d -= self.centre
        w = np.einsum("nij,nj->ni", self.W, d)
        value = 0.5 * float(np.vdot(d, w))
        w[0] = 0.0
        self.k.adjoint_add(w, w, False, self.stages.dt, self.span, self.cols, self.F, g)
        return value

    def add_hessian(self, v: FloatArray, out: FloatArray, delta: float = 0.0) -> None:
        """``out += S^T (W + delta M) S v`` for a direction ``v`` (n, m), in place."""
        q = self.pose(v, direction=True)
        w = np.einsum("nij,nj->ni", self.W, q)
        if delta:
            w += delta * self.metric * q
        w[0] = 0.0
        self.k.adjoint_add(w, w, False, self.stages.dt, self.span, self.cols, self.F, out)

    def weighted(self, weights: Weights, delta: float = 0.0) -> Weights:
        """``weights(k0, k1)`` of the Newton matrix with ``W_k + delta M`` added to the stage state weights.

        ``delta > 0``: the inertia correction (module docstring), in the Newton matrix only.
        """
        a, b = self.block[:, 0], self.block[:, 1]
        diagonal = self.first + self.diagonal
        shift = delta * self.metric

        def with_pose(k0: int, k1: int) -> tuple[FloatArray, FloatArray]:
            d_in, w_state = weights(k0, k1)
            lo = max(k0, 1)  # W_0 meets no variable
            if lo < k1:
                w_state[lo - k0 :, self.first :] += self.signs * self.W[lo:k1, a, b]
                if delta:
                    w_state[lo - k0 :, diagonal] += shift
            return d_in, w_state

        return with_pose

    def prepare(self) -> None:
        """Compile (or load) the two sweeps this term runs, on one stage of dummy data."""
        u = np.zeros((2, self.stages.m))
        out = np.empty((2, len(self.q0)))
        self.k.values(u, 1.0, np.zeros_like(self.stages.p0), self.span, self.cols, self.F, out)
        w = np.zeros((2, len(self.q0)))
        self.k.adjoint_add(w, w, False, 1.0, self.span, self.cols, self.F, np.zeros_like(u))
