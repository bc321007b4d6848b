"""Baseline washout methods: LQR optimal washout, classical washout, and sensation metrics.

Modules (imported on demand; nothing is imported here, so reading a scenario
with ``[lqr]`` or ``[classical]`` tables stays cheap):

* :mod:`.lqr` -- LQR optimal washout (augmented system, cross-term ARE, ``W(s)``);
* :mod:`.classical` -- classical washout (Reid & Nahon structure);
* :mod:`.tuning` -- the limit-driven bisection on one gain;
* :mod:`.tables` -- the scenario's ``[lqr]`` and ``[classical]`` tables;
* :mod:`.metrics` -- J, RMSE, peak error, correlation, workspace use;
* :mod:`.compare`, :mod:`.figure`, :mod:`.cli` -- ``qpwash compare``.
"""

__all__: list[str] = []
