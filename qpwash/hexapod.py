r"""Hexapod (Stewart platform) geometry: exact leg lengths and linear leg rows.

This is the geometry layer of the hexapod workspace (issue 13). It knows
nothing of the QP: it turns a platform pose into six leg lengths, exactly, and
linearises them into rows that a form can apply at every sample.

Conventions
-----------
* Axes are the simulator's body axes (:mod:`qpwash.simulator6`): x forward,
  y right, z **down**. The inertial (base) frame is parallel to the platform
  frame at the neutral pose.
* The pose is ``(x, y, z, phi, theta, psi)`` (:data:`POSE_NAMES`) of the
  platform's **motion centre**: the point whose displacement and attitude the
  simulator's ``x, y, z, phi, theta, psi`` describe (``Limits6``,
  ``platform_states6``). ``x, y, z`` [m] is its displacement from its neutral
  position, in the base frame; positive ``z`` is down, so raising the platform
  is negative ``z``. The angles [rad] rotate the platform about that point.
* The attitude is ``R = Rz(psi) Ry(theta) Rx(phi)`` (aerospace Z-Y-X Euler
  angles, platform to base): positive roll puts the right side down, positive
  pitch the nose up, positive yaw the nose right. To first order these are the
  simulator's small angles.
* Platform joint ``i`` sits at ``p_i`` in the platform frame (origin at the
  motion centre), base joint ``i`` at ``b_i`` in the base frame (origin at the
  neutral motion centre). Leg ``i`` is the vector ``t + R p_i - b_i`` and its
  length is ``l_i = |t + R p_i - b_i|``, ``t = (x, y, z)``.

Layout
------
The usual 6-6 Stewart layout: three joint pairs on each circle, 120 degrees
apart. Azimuths are measured from +x towards +y (about +z, i.e. nose right).
Platform pairs are centred on 0, 120, 240 degrees, base pairs on 60, 180,
300 degrees. Leg ``2k`` joins the platform joint at ``120 k - a_p`` to the base
joint at ``120 k - 60 + a_b``; leg ``2k + 1`` joins ``120 k + a_p`` to
``120 k + 60 - a_b`` (``a_p``, ``a_b``: the half-spacings). The base joint
plane lies ``neutral_height`` below the platform joint plane at the neutral
pose, and the motion centre ``centre_height`` above the platform joint plane:

.. math::
    p_i = (r_p \cos\beta_i, r_p \sin\beta_i, c), \qquad
    b_i = (r_b \cos\gamma_i, r_b \sin\gamma_i, c + h_0).

Rotating a pose by 120 degrees about z maps leg ``i`` onto leg ``i + 2``; all
six neutral lengths are equal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._util import did_you_mean
from .errors import InputError, ModelError

__all__ = [
    "HEXAPOD_PRESETS",
    "POSE_NAMES",
    "POSE_STATE_INDEX",
    "HexapodGeometry",
    "LegReport",
    "LinearRows",
    "StrokeRows",
    "cylinder_rows",
    "exact_leg_report",
    "hexapod_preset",
    "pose_from_states6",
    "rows_on_states6",
]

POSE_NAMES = ("x", "y", "z", "phi", "theta", "psi")
"""The pose coordinates, in the order every function of this module uses."""

POSE_STATE_INDEX = (6, 7, 8, 0, 1, 2)
"""Columns of :data:`qpwash.simulator6.STATE6_NAMES` that give :data:`POSE_NAMES`."""

_SIXTY = math.pi / 3.0


class LinearRows(NamedTuple):
    """Linearised leg lengths ``l(pose) ~= l0 + J (pose - pose0)``.

    Attributes
    ----------
    J
        Jacobian ``d l_i / d pose_j`` at ``pose0``, shape (6, 6) (or (n, 6, 6)).
    l0
        Exact leg lengths at ``pose0`` [m], shape (6,) (or (n, 6)).
    """

    J: NDArray[np.float64]
    l0: NDArray[np.float64]


class StrokeRows(NamedTuple):
    """Linear stroke limits ``lower <= F pose <= upper`` on one sample's pose.

    They are ``l_min <= l0 + J (pose - pose0) <= l_max`` with ``F = J``,
    ``lower = l_min - l0 + J pose0`` and ``upper = l_max - l0 + J pose0``.

    Attributes
    ----------
    F
        Row matrix on the pose (:data:`POSE_NAMES` order), shape (6, 6) (or (n, 6, 6)).
    lower, upper
        Bounds [m], shape (6,) (or (n, 6)).
    """

    F: NDArray[np.float64]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]

    @property
    def centre(self) -> NDArray[np.float64]:
        """``(lower + upper) / 2``: the rows read ``|F pose - centre| <= half_width``."""
        return 0.5 * (self.lower + self.upper)

    @property
    def half_width(self) -> NDArray[np.float64]:
        """``(upper - lower) / 2 = (l_max - l_min) / 2`` [m]."""
        return 0.5 * (self.upper - self.lower)


def _number(owner: str, name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ModelError(f"{owner} field {name!r} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ModelError(f"{owner} field {name!r} must be finite, got {value}")
    return float(value)


@dataclass(frozen=True)
class HexapodGeometry:
    """A symmetric 6-6 Stewart platform, in SI units (see the module docstring).

    Parameters
    ----------
    base_radius
        Radius ``r_b`` of the base joint circle [m], > 0.
    platform_radius
        Radius ``r_p`` of the platform joint circle [m], > 0.
    base_half_spacing
        Half the angle between the two joints of a base pair [rad], in (0, pi/3).
    platform_half_spacing
        Half the angle between the two joints of a platform pair [rad], in (0, pi/3).
    neutral_height
        Height ``h_0`` of the platform joint plane above the base joint plane
        at the neutral pose [m], > 0.
    l_min, l_max
        Shortest and longest leg length (joint centre to joint centre) [m],
        ``0 < l_min < neutral length < l_max``.
    centre_height
        Height ``c`` of the motion centre (the point the pose refers to) above
        the platform joint plane [m], finite; negative puts it below.
    """

    base_radius: float
    platform_radius: float
    base_half_spacing: float
    platform_half_spacing: float
    neutral_height: float
    l_min: float
    l_max: float
    centre_height: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, _number("HexapodGeometry", f.name, getattr(self, f.name)))
        for name in ("base_radius", "platform_radius", "neutral_height", "l_min"):
            if not getattr(self, name) > 0:
                raise ModelError(f"HexapodGeometry field {name!r} must be > 0, got {getattr(self, name)}")
        for name in ("base_half_spacing", "platform_half_spacing"):
            value = getattr(self, name)
            if not 0 < value < _SIXTY:
                raise ModelError(
                    f"HexapodGeometry field {name!r} must be in (0, pi/3) rad, i.e. (0, 60) deg, "
                    f"got {value} rad ({math.degrees(value):.6g} deg)"
                )
        neutral = self.neutral_length
        if not self.l_min < neutral < self.l_max:
            raise ModelError(
                f"HexapodGeometry needs l_min < neutral leg length < l_max, got "
                f"l_min = {self.l_min}, neutral = {neutral:.6g}, l_max = {self.l_max} [m]"
            )

    # ------------------------------------------------------------ joints
    def _azimuths(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        k = np.repeat(np.arange(3), 2) * (2.0 * math.pi / 3.0)
        sign = np.tile([-1.0, 1.0], 3)
        platform = k + sign * self.platform_half_spacing
        base = k + sign * (_SIXTY - self.base_half_spacing)
        return platform, base

    def platform_joints(self) -> NDArray[np.float64]:
        """Platform joints ``p_i`` in the platform frame [m], shape (6, 3), leg order."""
        platform, _ = self._azimuths()
        r = self.platform_radius
        return np.column_stack([r * np.cos(platform), r * np.sin(platform), np.full(6, self.centre_height)])

    def base_joints(self) -> NDArray[np.float64]:
        """Base joints ``b_i`` in the base frame [m], shape (6, 3), leg order."""
        _, base = self._azimuths()
        r = self.base_radius
        z = self.centre_height + self.neutral_height
        return np.column_stack([r * np.cos(base), r * np.sin(base), np.full(6, z)])

    @property
    def neutral_length(self) -> float:
        """Leg length at the neutral pose [m] (the same for all six legs)."""
        platform, base = self._azimuths()
        dx = self.platform_radius * math.cos(platform[0]) - self.base_radius * math.cos(base[0])
        dy = self.platform_radius * math.sin(platform[0]) - self.base_radius * math.sin(base[0])
        return math.sqrt(dx * dx + dy * dy + self.neutral_height**2)

    @property
    def stroke(self) -> float:
        """``l_max - l_min`` [m]."""
        return self.l_max - self.l_min

    # ------------------------------------------------------------ kinematics
    def _legs(self, pose: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Leg vectors (n, 6, 3) and the rotation matrices (n, 3, 3) of poses (n, 6)."""
        R = _rotation(pose[:, 3], pose[:, 4], pose[:, 5])
        rp = np.einsum("nab,ib->nia", R, self.platform_joints())
        legs = pose[:, None, :3] + rp - self.base_joints()[None]
        return legs, R

    def leg_lengths(self, pose: ArrayLike) -> NDArray[np.float64]:
        """Exact leg lengths [m] of ``pose``.

        Parameters
        ----------
        pose
            Shape (6,) or (n, 6), columns :data:`POSE_NAMES` [m, m, m, rad, rad, rad].

        Returns
        -------
        lengths
            Shape (6,) or (n, 6).
        """
        poses, single = _poses(pose)
        legs, _ = self._legs(poses)
        lengths = np.linalg.norm(legs, axis=2)
        return lengths[0] if single else lengths

    def neutral_lengths(self) -> NDArray[np.float64]:
        """Exact leg lengths at the neutral pose [m], shape (6,)."""
        return self.leg_lengths(np.zeros(6))

    def jacobian(self, pose0: ArrayLike) -> NDArray[np.float64]:
        """Analytic Jacobian ``d l_i / d pose_j`` at ``pose0``.

        ``d l_i / d t = n_i`` and ``d l_i / d a = n_i . (dR/da) p_i`` for each
        angle ``a``, with ``n_i`` the unit vector along leg ``i``.

        Parameters
        ----------
        pose0
            Shape (6,) or (n, 6), columns :data:`POSE_NAMES`.

        Returns
        -------
        J
            Shape (6, 6) (rows legs, columns :data:`POSE_NAMES`) or (n, 6, 6).
        """
        poses, single = _poses(pose0)
        legs, _ = self._legs(poses)
        lengths = np.linalg.norm(legs, axis=2)
        if not np.all(lengths > 0):
            raise InputError("jacobian: a leg has zero length at this pose (joints coincide)")
        unit = legs / lengths[..., None]
        J = np.empty((poses.shape[0], 6, 6))
        J[:, :, :3] = unit
        p = self.platform_joints()
        for col, dR in enumerate(_rotation_derivatives(poses[:, 3], poses[:, 4], poses[:, 5])):
            J[:, :, 3 + col] = np.einsum("nia,nab,ib->ni", unit, dR, p)
        return J[0] if single else J

    def leg_hessian(self, pose: ArrayLike, weights: ArrayLike) -> NDArray[np.float64]:
        r"""The weighted sum of the legs' Hessians ``sum_i w_i d^2 l_i / d pose^2`` at ``pose``.

        With ``v_i = t + R p_i - b_i``, ``l_i = |v_i|``, ``n_i = v_i / l_i`` and
        ``V_i = d v_i / d pose`` (3 x 6: the identity on ``t``, ``(dR/da) p_i``
        on each angle ``a``),

        .. math::
            \nabla^2 l_i = \frac{1}{l_i} \big(V_i^T V_i - \nabla l_i \nabla l_i^T\big)
            + \Big[ n_i \cdot \frac{\partial^2 R}{\partial a\, \partial b}\, p_i \Big]_{a, b\ \text{angles}},

        the first term positive semidefinite (a length is convex in the
        translation), the second on the angles only and indefinite.

        Parameters
        ----------
        pose
            Shape (6,) or (n, 6), columns :data:`POSE_NAMES`.
        weights
            Per leg, shape (6,) or (n, 6) (the legs' multipliers of a sequential QP).

        Returns
        -------
        H
            Shape (6, 6) or (n, 6, 6) [1/m for translation pairs, 1 for mixed, m for angle pairs].
        """
        poses, single = _poses(pose)
        w = np.broadcast_to(np.asarray(weights, dtype=float), poses.shape)
        legs, _ = self._legs(poses)
        lengths = np.linalg.norm(legs, axis=2)
        if not np.all(lengths > 0):
            raise InputError("leg_hessian: a leg has zero length at this pose (joints coincide)")
        unit = legs / lengths[..., None]
        p = self.platform_joints()
        first = _rotation_derivatives(poses[:, 3], poses[:, 4], poses[:, 5])
        second = _rotation_second_derivatives(poses[:, 3], poses[:, 4], poses[:, 5])
        out = np.zeros((poses.shape[0], 6, 6))
        V = np.zeros((poses.shape[0], 3, 6))
        V[:, :, :3] = np.eye(3)
        for i in range(6):
            if not np.any(w[:, i]):
                continue
            for col, dR in enumerate(first):
                V[:, :, 3 + col] = dR @ p[i]
            grad = np.einsum("na,naj->nj", unit[:, i], V)
            H = np.einsum("nai,naj->nij", V, V) - grad[:, :, None] * grad[:, None, :]
            H /= lengths[:, i, None, None]
            for (a, b), d2R in second.items():
                term = np.einsum("na,na->n", unit[:, i], d2R @ p[i])
                H[:, 3 + a, 3 + b] += term
                if a != b:
                    H[:, 3 + b, 3 + a] += term
            out += w[:, i, None, None] * H
        return out[0] if single else out

    def linear_rows(self, pose0: ArrayLike) -> LinearRows:
        """``(J, l0)`` with ``l(pose) ~= l0 + J (pose - pose0)``, exact to first order.

        ``pose0`` of shape (6,) gives ``J`` (6, 6) and ``l0`` (6,); of shape
        (n, 6) gives one linearisation per sample, (n, 6, 6) and (n, 6).
        """
        return LinearRows(J=self.jacobian(pose0), l0=self.leg_lengths(pose0))

    def stroke_rows(self, pose0: ArrayLike = (0.0,) * 6) -> StrokeRows:
        """Linearised stroke limits ``lower <= F pose <= upper`` about ``pose0``.

        The default ``pose0`` is the neutral pose: then the same six rows hold
        at every sample, ``lower = l_min - l_n`` and ``upper = l_max - l_n``
        with ``l_n`` the neutral length. A ``pose0`` of shape (n, 6) (a
        re-linearisation about a previous solution) gives per-sample rows,
        ``F`` (n, 6, 6) and bounds (n, 6).
        """
        poses, single = _poses(pose0)
        J, l0 = self.linear_rows(poses)
        shift = np.einsum("nij,nj->ni", J, poses) - l0
        lower, upper = self.l_min + shift, self.l_max + shift
        if single:
            return StrokeRows(F=J[0], lower=lower[0], upper=upper[0])
        return StrokeRows(F=J, lower=lower, upper=upper)

    def as_dict(self) -> dict[str, float]:
        """The parameters as a plain dictionary (angles in radians)."""
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}


def _poses(pose: ArrayLike) -> tuple[NDArray[np.float64], bool]:
    try:
        arr = np.asarray(pose, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"pose must be numeric with shape (6,) or (n, 6), got {pose!r:.60}") from None
    single = arr.ndim == 1
    if single:
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != 6 or arr.shape[0] < 1:
        raise InputError(f"pose must have shape (6,) or (n, 6) in order {POSE_NAMES}, got {np.shape(pose)}")
    if not np.all(np.isfinite(arr)):
        raise InputError("pose must be finite (no NaN or inf)")
    return arr, single


def _rotation(
    phi: NDArray[np.float64], theta: NDArray[np.float64], psi: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``Rz(psi) Ry(theta) Rx(phi)``, shape (n, 3, 3)."""
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    R = np.empty((phi.shape[0], 3, 3))
    R[:, 0, 0] = cp * ct
    R[:, 0, 1] = cp * st * sf - sp * cf
    R[:, 0, 2] = cp * st * cf + sp * sf
    R[:, 1, 0] = sp * ct
    R[:, 1, 1] = sp * st * sf + cp * cf
    R[:, 1, 2] = sp * st * cf - cp * sf
    R[:, 2, 0] = -st
    R[:, 2, 1] = ct * sf
    R[:, 2, 2] = ct * cf
    return R


def _axis(angle: NDArray[np.float64], axis: int, order: int) -> NDArray[np.float64]:
    """Elementary rotation about ``axis`` (0 x, 1 y, 2 z) or its ``order``-th derivative (0..2), (n, 3, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    M = np.zeros((angle.shape[0], 3, 3))
    if order == 1:
        c, s = -s, c  # d/da of (cos, sin)
    elif order == 2:
        c, s = -c, -s  # d2/da2 of (cos, sin)
    else:
        M[:, axis, axis] = 1.0
    M[:, i, i] = c
    M[:, j, j] = c
    M[:, i, j] = -s
    M[:, j, i] = s
    return M


def _rotation_derivatives(
    phi: NDArray[np.float64], theta: NDArray[np.float64], psi: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``dR/dphi, dR/dtheta, dR/dpsi`` of ``R = Rz Ry Rx``, each (n, 3, 3)."""
    Rx, Ry, Rz = _axis(phi, 0, 0), _axis(theta, 1, 0), _axis(psi, 2, 0)
    dRx, dRy, dRz = _axis(phi, 0, 1), _axis(theta, 1, 1), _axis(psi, 2, 1)
    return Rz @ Ry @ dRx, Rz @ dRy @ Rx, dRz @ Ry @ Rx


def _rotation_second_derivatives(
    phi: NDArray[np.float64], theta: NDArray[np.float64], psi: NDArray[np.float64]
) -> dict[tuple[int, int], NDArray[np.float64]]:
    """``d2R / da_i da_j`` of ``R = Rz Ry Rx`` for the angles ``(phi, theta, psi)`` = 0, 1, 2, ``i <= j``."""
    angles = (phi, theta, psi)
    factors = [[_axis(a, axis, order) for order in range(3)] for axis, a in enumerate(angles)]
    out = {}
    for i in range(3):
        for j in range(i, 3):
            orders = [0, 0, 0]
            orders[i] += 1
            orders[j] += 1
            out[(i, j)] = factors[2][orders[2]] @ factors[1][orders[1]] @ factors[0][orders[0]]
    return out


def pose_from_states6(states: ArrayLike) -> NDArray[np.float64]:
    """The pose (n, 6) in :data:`POSE_NAMES` order from ``platform_states6`` output (n, 9)."""
    arr = np.asarray(states, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 9:
        raise InputError(f"states must have shape (n, 9) (STATE6_NAMES), got {arr.shape}")
    return arr[:, list(POSE_STATE_INDEX)]


def rows_on_states6(F: ArrayLike) -> NDArray[np.float64]:
    """Rows on the pose, (..., 6), spread onto the nine ``STATE6_NAMES`` columns, (..., 9).

    ``rows_on_states6(F) @ states[k] == F @ pose[k]``; the velocity columns are zero.
    """
    arr = np.asarray(F, dtype=float)
    if arr.ndim < 1 or arr.shape[-1] != 6:
        raise InputError(f"rows must have a last axis of 6 (POSE_NAMES), got shape {arr.shape}")
    out = np.zeros((*arr.shape[:-1], 9))
    out[..., list(POSE_STATE_INDEX)] = arr
    return out


# ---------------------------------------------------------------- presets
def _deg(value: float) -> float:
    return math.radians(value)


HEXAPOD_PRESETS: dict[str, HexapodGeometry] = {
    # Generic, not a real machine: a desk-size hexapod sized so that the workspace is of the
    # Eclipse-II's order (pure heave about +-39 mm, pure surge or sway about +-55 to 64 mm).
    "generic": HexapodGeometry(
        base_radius=0.25,
        platform_radius=0.18,
        base_half_spacing=_deg(10.0),
        platform_half_spacing=_deg(10.0),
        neutral_height=0.25,
        l_min=0.2644,
        l_max=0.3304,
        centre_height=0.0,
    ),
    # Generic, not a real machine: a motion base of the 1 m class (leg stroke 0.6 m).
    "generic-1m": HexapodGeometry(
        base_radius=1.0,
        platform_radius=0.7,
        base_half_spacing=_deg(10.0),
        platform_half_spacing=_deg(15.0),
        neutral_height=1.2,
        l_min=1.035,
        l_max=1.635,
        centre_height=0.0,
    ),
    # The SIMONA Research Simulator (TU Delft): the motion limiter's geometry data (source below).
    "simona": HexapodGeometry(
        base_radius=1.650,
        platform_radius=1.600,
        base_half_spacing=math.asin(3.0 / 16.5),
        platform_half_spacing=math.asin(1.0 / 16.0),
        neutral_height=2.39,
        l_min=2.131,
        l_max=3.281,
        centre_height=0.0,
    ),
}
"""Named hexapod geometries: ``simona`` is a real machine, ``generic`` and ``generic-1m`` are not.

``simona``
    The SIMONA Research Simulator of TU Delft, as its motion software
    (DUECA module ``MotionLimiter``, by O. Stroosma, revision 1.51 of
    2019-04-08) states it under ``// SIMONA geometry data``: upper gimbal
    radius 1.600 m, lower gimbal radius 1.650 m, upper gimbal spacing
    ``2 asin(1/16)``, lower gimbal spacing ``2 asin(3/16.5)`` (full angles
    between the two joints of a pair, in radians: the joints of a pair are
    0.200 m and 0.600 m apart), neutral height 2.39 m (the lower gimbal plane
    below the upper one; an older 2.345 m is left in a comment), jack length
    2.131 to 3.281 m (stroke 1.15 m; the limiter itself keeps 0.02 m from
    each end). Read in the copy of that file in the public repository
    ``aamatteo/SenecaABC`` (commit ebf179dd678af1287c01b266fffaa3b0d4b5511c,
    ``JordyAudio2/SenecaABC/SRSMotion/motion-limiter/MotionLimiter.cxx``); its
    engine (``MotionLimiterEngine.cxx``) centres the upper pairs on 0, 120 and
    240 deg and the lower pairs 60 deg apart from them, as this module does,
    and measures a jack from upper to lower gimbal point. The pose refers to
    the upper gimbal centroid (``centre_height = 0``). The neutral leg is
    2.7061 m, within 0.1 mm of mid-stroke (2.706 m): the numbers are
    consistent. This is a software parameter set, not a table of a
    peer-reviewed paper; it was not checked against Koekebakker's thesis
    (*Model based control of a flight simulator motion system*, TU Delft,
    2001), whose geometry table was not available.

``generic``
    Base radius 0.25 m, platform radius 0.18 m, half-spacings 10 deg on both,
    neutral height 0.25 m (neutral leg 0.2974 m), legs 0.2644 to 0.3304 m
    (stroke 66 mm, neutral within 0.02 mm of mid-stroke), motion centre in the
    platform joint plane. Sized to the Eclipse-II's workspace (``Limits6``
    preset ``eclipse-ii``: ``x_max = y_max = 0.0372`` m, ``z_max = 0.0393``
    m): pure heave reaches +40 mm down and -38 mm up, pure surge -59 to +64 mm,
    pure sway +-55 mm, pure roll and pitch about +-0.22 rad, pure yaw +-0.31
    rad. So within the 37.2 mm cylinder the legs bind on heave and on combined
    translation and tilt, not on pure surge or sway.
``generic-1m``
    Base radius 1.0 m, platform radius 0.7 m, half-spacings 10 deg (base) and
    15 deg (platform), neutral height 1.2 m (neutral leg 1.335 m), legs 1.035 to
    1.635 m (stroke 0.6 m, neutral within 0.4 mm of mid-stroke): the scale of a small
    full-motion flight-simulator base, for hexapod rides that need room.
"""


def hexapod_preset(name: str) -> HexapodGeometry:
    """Return the hexapod preset ``name``, or raise :class:`ModelError` naming the choices."""
    try:
        return HEXAPOD_PRESETS[name]
    except KeyError:
        raise ModelError(f"unknown hexapod preset {name!r}{did_you_mean(name, HEXAPOD_PRESETS)}") from None


# ---------------------------------------------------------------- exact legs after a solve
@dataclass(frozen=True)
class LegReport:
    """Exact leg lengths of a trajectory against the strokes.

    Excesses are the positive parts ``max_k (l_i(k) - l_max)`` and
    ``max_k (l_min - l_i(k))``, 0 when the leg stays within; the relative ones
    are divided by the stroke ``l_max - l_min``.

    Attributes
    ----------
    over_max, under_min
        Per leg (6 values) [m].
    over_max_rel, under_min_rel
        Per leg, relative to the stroke.
    margin
        Per leg, ``min_k min(l_max - l_i(k), l_i(k) - l_min)`` [m]; negative
        where the leg leaves its stroke.
    length_min, length_max
        Per leg, the shortest and longest exact length seen [m].
    worst, worst_rel
        The largest excess over all legs and both ends [m], and relative.
    worst_leg, worst_sample
        Where ``worst`` occurs (leg 0..5, sample index); -1 when nothing exceeds.
    worst_side
        ``"max"``, ``"min"`` or ``""`` (nothing exceeds).
    """

    over_max: tuple[float, ...]
    under_min: tuple[float, ...]
    over_max_rel: tuple[float, ...]
    under_min_rel: tuple[float, ...]
    margin: tuple[float, ...]
    length_min: tuple[float, ...]
    length_max: tuple[float, ...]
    worst: float
    worst_rel: float
    worst_leg: int
    worst_sample: int
    worst_side: str

    @property
    def ok(self) -> bool:
        """True when every leg stays within its stroke at every sample."""
        return self.worst == 0.0

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dictionary (lists of floats, ints, a string)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = list(value) if isinstance(value, tuple) else value
        return out


def exact_leg_report(geometry: HexapodGeometry, poses: ArrayLike) -> LegReport:
    """Exact (nonlinear) leg lengths of ``poses`` against ``geometry``'s strokes.

    Parameters
    ----------
    geometry
        The hexapod.
    poses
        Shape (6,) or (n, 6), columns :data:`POSE_NAMES` (e.g. from
        :func:`pose_from_states6`).

    Returns
    -------
    LegReport
    """
    if not isinstance(geometry, HexapodGeometry):
        raise InputError(f"exact_leg_report needs a HexapodGeometry, got {type(geometry).__name__}")
    arr, _ = _poses(poses)
    lengths = geometry.leg_lengths(arr)
    over = lengths - geometry.l_max  # (n, 6)
    under = geometry.l_min - lengths
    over_max = np.maximum(over.max(axis=0), 0.0)
    under_min = np.maximum(under.max(axis=0), 0.0)
    margin = np.minimum(-over, -under).min(axis=0)
    stroke = geometry.stroke
    both = np.maximum(over, under)  # (n, 6)
    k, leg = np.unravel_index(int(np.argmax(both)), both.shape)
    worst = max(float(both[k, leg]), 0.0)
    exceeded = worst > 0.0
    return LegReport(
        over_max=tuple(float(v) for v in over_max),
        under_min=tuple(float(v) for v in under_min),
        over_max_rel=tuple(float(v) / stroke for v in over_max),
        under_min_rel=tuple(float(v) / stroke for v in under_min),
        margin=tuple(float(v) for v in margin),
        length_min=tuple(float(v) for v in lengths.min(axis=0)),
        length_max=tuple(float(v) for v in lengths.max(axis=0)),
        worst=worst,
        worst_rel=worst / stroke,
        worst_leg=int(leg) if exceeded else -1,
        worst_sample=int(k) if exceeded else -1,
        worst_side=("max" if over[k, leg] >= under[k, leg] else "min") if exceeded else "",
    )


# ---------------------------------------------------------------- the Eclipse-II cylinder
def cylinder_rows(
    radius: float, sides: int, inner: bool = True, symmetric: bool = True
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    r"""The cylindrical x-y workspace ``x^2 + y^2 <= r^2`` as a regular polygon.

    Face ``i`` has the outward normal at ``a_i = 2 pi i / sides`` and reads
    ``x cos a_i + y sin a_i <= g`` with ``g = r cos(pi / sides)`` (``inner``:
    the polygon inscribed in the circle, its vertices on it, so it lies inside
    the disc and is conservative) or ``g = r`` (outer: circumscribed, it
    contains the disc and is not conservative by up to ``1/cos(pi/sides) - 1``
    at its vertices). The inner polygon contains the disc of radius
    ``r cos(pi / sides)``.

    Parameters
    ----------
    radius
        Cylinder radius [m], finite, > 0 (Eclipse-II: 0.0372).
    sides
        Number of polygon faces. With ``symmetric`` it must be even and >= 4;
        otherwise >= 3.
    inner
        Inscribed (True) or circumscribed (False) polygon.
    symmetric
        True: the rows are meant as ``|F q| <= g`` (the six-DOF design's
        coupling form, one signed multiplier per row). A row ``|.|`` is a pair
        of opposite faces, so ``sides`` must be even and there are
        ``sides / 2`` rows (``a_i = 2 pi i / sides`` for ``i < sides/2``).
        An odd ``sides`` would silently become a ``2 sides``-gon, so it is
        refused. False: one-sided rows ``F q <= g``, ``sides`` rows, any
        ``sides >= 3``.

    Returns
    -------
    F, g
        ``F`` of shape (m, 2) on ``(x, y)``, ``g`` of shape (m,) [m].
    """
    r = _number("cylinder_rows", "radius", radius)
    if not r > 0:
        raise InputError(f"cylinder_rows radius must be > 0, got {r}")
    if isinstance(sides, bool) or not isinstance(sides, (int, np.integer)):
        raise InputError(f"cylinder_rows sides must be an integer, got {sides!r}")
    n = int(sides)
    if n < 3:
        raise InputError(f"cylinder_rows sides must be >= 3, got {n}")
    if symmetric and n % 2:
        raise InputError(
            f"cylinder_rows with symmetric |.| rows needs an even number of sides "
            f"(opposite faces pair), got {n}"
        )
    m = n // 2 if symmetric else n
    a = 2.0 * math.pi * np.arange(m) / n
    F = np.column_stack([np.cos(a), np.sin(a)])
    g = np.full(m, r * math.cos(math.pi / n) if inner else r)
    return F, g
