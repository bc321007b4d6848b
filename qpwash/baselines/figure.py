"""The four-panel comparison figure of Cho et al., Figs. 3-5.

(a) angular velocity ``theta_dot`` [rad/s], (b) linear acceleration ``a_x``
[m/s^2], (c) sensed angular velocity ``q_hat`` [rad/s], (d) sensed specific
force ``a_hat`` [m/s^2] (for the other pairs of a six-DOF ride, their own
channels: :data:`PANELS`); the real motion against each method, with the
simulator's limits dotted in (a) and (b) (named in the panel title instead
when the curves stay below a quarter of the limit). Drawn on an Agg canvas (no pyplot), from
trajectories only (never from a QP vector).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..simulator import SimulatorLimits
from ..trajectory import Trajectory

__all__ = ["LABELS", "PANELS", "comparison_figure"]

LABELS = {"qp": "QP", "lqr": "LQR (tuned)", "classical": "classical (tuned)"}
"""Legend label of each method."""

PANELS: dict[str, tuple[tuple[str, str], ...]] = {
    "pitch-surge": (
        ("angular velocity", "theta_dot [rad/s]"),
        ("linear acceleration", "a_x [m/s$^2$]"),
        ("sensed angular velocity", "q_hat [rad/s]"),
        ("sensed specific force", "a_hat [m/s$^2$]"),
    ),
    "roll-sway": (
        ("roll rate", "phi_dot [rad/s]"),
        ("lateral acceleration", "a_y [m/s$^2$]"),
        ("sensed roll rate", "p_hat [rad/s]"),
        ("sensed lateral specific force", "f_y_hat [m/s$^2$]"),
    ),
    "yaw-heave": (
        ("yaw rate", "psi_dot [rad/s]"),
        ("vertical acceleration", "a_z [m/s$^2$]"),
        ("sensed yaw rate", "r_hat [rad/s]"),
        ("sensed vertical specific force", "f_z_hat [m/s$^2$]"),
    ),
}
"""Panel titles and axis labels per pair of a six-DOF ride (the 2-DOF figure is ``pitch-surge``)."""

_STYLE = {
    "real": {"color": "black", "lw": 1.6, "ls": "-"},
    "qp": {"color": "tab:red", "lw": 1.4, "ls": "-"},
    "lqr": {"color": "tab:blue", "lw": 1.3, "ls": "--"},
    "classical": {"color": "tab:green", "lw": 1.2, "ls": "-."},
}


def comparison_figure(
    trajectories: Mapping[str, Trajectory],
    limits: SimulatorLimits,
    path: Path,
    *,
    title: str = "",
    pair: str = "pitch-surge",
) -> Any:
    """Write the four-panel PNG to ``path``; return the matplotlib ``Figure``.

    Parameters
    ----------
    trajectories
        Method name (keys of :data:`LABELS`) to trajectory; all on the same ride.
    limits
        The limits drawn in panels (a) and (b).
    path
        Output file (PNG).
    title
        Figure title.
    pair
        The pair of a six-DOF ride the trajectories are (:data:`PANELS`): it names the panels.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not trajectories:
        raise ValueError("need at least one trajectory to plot")
    first = next(iter(trajectories.values()))
    t = first.t
    if pair not in PANELS:
        raise ValueError(f"unknown pair {pair!r}; expected one of {', '.join(PANELS)}")
    names = PANELS[pair]
    picks = (
        (lambda tr: tr.u_s[:, 0], first.u_a[:, 0], limits.theta_dot_max),
        (lambda tr: tr.u_s[:, 1], first.u_a[:, 1], limits.a_max),
        (lambda tr: tr.y_s[:, 0], first.y_a[:, 0], math.inf),
        (lambda tr: tr.y_s[:, 1], first.y_a[:, 1], math.inf),
    )
    panels = [
        (f"({letter}) {name}", ylabel, *pick)
        for letter, (name, ylabel), pick in zip("abcd", names, picks, strict=True)
    ]
    fig = Figure(figsize=(11, 7.5))
    FigureCanvasAgg(fig)  # no pyplot, no global backend state
    axes = fig.subplots(2, 2, sharex=True)
    for ax, (label, ylabel, pick, real, limit) in zip(axes.flat, panels, strict=True):
        ax.plot(t, real, label="real motion", **_STYLE["real"])
        for name, tr in trajectories.items():
            ax.plot(t, pick(tr), label=LABELS.get(name, name), **_STYLE.get(name, {}))
        peak = max(
            float(np.max(np.abs(real))), *(float(np.max(np.abs(pick(tr)))) for tr in trajectories.values())
        )
        if math.isfinite(limit) and peak >= 0.25 * limit:
            for sign in (1, -1):
                ax.axhline(sign * limit, color="grey", lw=0.8, ls=":")
        elif math.isfinite(limit):  # a far-away limit would flatten the curves (cf. the paper's Fig. 4a)
            label += f"  (limit ±{limit:g} off scale)"
        ax.set_title(label, loc="left", fontsize=10)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("t [s]")
    handles, names = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, names, loc="upper center", ncol=len(names), fontsize=9, bbox_to_anchor=(0.5, 0.96))
    if title:
        fig.suptitle(title)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.945))
    fig.savefig(path, dpi=120, format="png")
    return fig
