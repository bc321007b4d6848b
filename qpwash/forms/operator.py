"""Matrix-free QP (Cho et al., Sec. 3.2): FFT Toeplitz products, O(N) memory.

The vector layout is the condensed form's (``x = [theta_dot(0), a_x(0), ...]``).

* ``K`` and ``K^T``: each nonzero channel of the block Toeplitz ``K`` is a lower
  triangular Toeplitz matrix ``T_pq`` (the paper's T_11, T_21, T_22); its
  product is a linear convolution done with ``rfft`` of length >= 2(N+1) - 1,
  the transpose a correlation with the conjugate spectrum.
* ``H = 2 (K^T Q_e K + R_s)`` from those two.
* ``M`` (theta, v) and ``L`` (d) by cumulative sums, O(N); the transposes by
  reversed cumulative sums.
* ``F = [I; -I; M; -M; L N; -L N]`` (Eq. 15) stacked from the above.

Nothing of size N^2 is formed; the kernels' spectra take 3 (N+1) complex numbers.

A receding-horizon window (:meth:`qpwash.problem.WashoutProblem.window`) is
taken as the condensed form takes it: the free response of ``x0`` enters
``c``, the free motion of ``p0`` shifts the limits of the rows of ``M`` and
``L`` (:meth:`OperatorQP.offsets`), and a terminal condition adds the rows
``theta`` and ``d`` after the last input (upper, lower, upper, lower) and the
equality ``v = 0`` there (:meth:`OperatorQP.terminal_rows`), in the
condensed form's row order (``g_rows``, ``A_eq``, ``b_eq``).

A solver that does not need them (``fftcg``) calls :meth:`ToeplitzFFT.release`:
later products with ``K``, ``K^T`` and ``H`` then run the state-space recursion
of the same Markov parameters (:func:`state_space_hessian`), the same matrices
to rounding, in O(N) time and with no buffer beyond the output.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft as sfft
from numba import njit
from numpy.typing import NDArray
from scipy.sparse.linalg import LinearOperator

from ..problem import WashoutProblem
from ._rows import from_rows, from_terminal_rows, to_rows

__all__ = [
    "OperatorData",
    "OperatorQP",
    "ToeplitzFFT",
    "cumsum_operator",
    "displacement_operator",
    "operator_form",
    "sensation_error",
    "state_space_gradient",
    "state_space_hessian",
]

FloatArray = NDArray[np.float64]


class ToeplitzFFT:
    """Products with a block lower-triangular Toeplitz matrix given by (n, p, q) kernels.

    Parameters
    ----------
    h
        Markov parameters ``h_0 .. h_{n-1}``, shape (n, 2, 2). Channels that are
        identically zero are skipped.
    workers
        Passed to :mod:`scipy.fft` (``None``: the kernels' spectra by
        :mod:`numpy.fft`, which gives the same numbers and keeps no plan cache,
        about 16 bytes per sample at large N).
    state_space
        The model ``(A, B, C, D)`` whose Markov parameters ``h`` are; needed
        by :meth:`release`.
    """

    def __init__(
        self,
        h: FloatArray,
        *,
        workers: int | None = None,
        state_space: tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None = None,
    ) -> None:
        self.n = int(h.shape[0])
        self.nfft = sfft.next_fast_len(2 * self.n - 1, real=True)
        self.workers = workers
        self.state_space = state_space
        self.channels: list[tuple[int, int]] = [
            (p, q) for p in range(h.shape[1]) for q in range(h.shape[2]) if np.any(h[:, p, q])
        ]
        if workers is None:
            self.spectra = {pq: np.fft.rfft(h[:, pq[0], pq[1]], self.nfft) for pq in self.channels}
        else:
            self.spectra = {
                pq: sfft.rfft(h[:, pq[0], pq[1]], self.nfft, workers=workers) for pq in self.channels
            }

    @property
    def released(self) -> bool:
        """Whether :meth:`release` dropped the spectra (products run the state-space recursion)."""
        return not self.spectra and bool(self.channels)

    def release(self) -> None:
        """Drop the kernels' spectra (3 (N+1) complex numbers); later products run the recursion.

        Raises
        ------
        ValueError
            If the object was built without ``state_space``.
        """
        if self.state_space is None:
            raise ValueError("release() needs the state-space model (ToeplitzFFT(..., state_space=...))")
        self.spectra = {}

    def _apply(self, X: FloatArray, transpose: bool) -> FloatArray:
        # Lean on memory (N = 1e6 and beyond): one input spectrum buffer, one
        # accumulator per output channel, products formed in place, and one
        # real buffer for the inverse transforms (numpy.fft writes into them).
        size = self.nfft // 2 + 1
        acc: dict[int, NDArray[np.complex128]] = {}
        spectrum = np.empty(size, dtype=np.complex128)
        for src in sorted({p if transpose else q for p, q in self.channels}):
            np.fft.rfft(X[:, src], self.nfft, out=spectrum)
            pairs = [(p, q) for p, q in self.channels if (p if transpose else q) == src]
            for i, (p, q) in enumerate(pairs):
                dst = q if transpose else p
                kernel = self.spectra[(p, q)]
                last = i == len(pairs) - 1
                if dst not in acc:
                    acc[dst] = np.conjugate(kernel) if transpose else kernel.copy()
                    acc[dst] *= spectrum
                elif last:  # the input spectrum is not needed again: multiply in place
                    if transpose:
                        np.conjugate(spectrum, out=spectrum)
                        spectrum *= kernel
                        np.conjugate(spectrum, out=spectrum)
                    else:
                        spectrum *= kernel
                    acc[dst] += spectrum
                else:
                    acc[dst] += (np.conjugate(kernel) if transpose else kernel) * spectrum
        del spectrum
        real = np.empty(self.nfft)
        Y = np.zeros_like(X)
        for dst in sorted(acc):
            np.fft.irfft(acc.pop(dst), self.nfft, out=real)
            Y[:, dst] = real[: self.n]
        return Y

    def matvec(self, x: FloatArray) -> FloatArray:
        """``K x`` for an interleaved vector of length 2n."""
        X = np.asarray(x, dtype=float).reshape(self.n, 2)
        if self.released:
            return self._recursion(X, _MODE_K).reshape(-1)
        return self._apply(X, False).reshape(-1)

    def rmatvec(self, y: FloatArray) -> FloatArray:
        """``K^T y`` for an interleaved vector of length 2n."""
        Y = np.asarray(y, dtype=float).reshape(self.n, 2)
        if self.released:
            return self._recursion(Y, _MODE_KT).reshape(-1)
        return self._apply(Y, True).reshape(-1)

    def _recursion(self, X: FloatArray, mode: int) -> FloatArray:
        assert self.state_space is not None
        out = np.empty((self.n, 2))
        A, B, C, D = _model_arrays(self.state_space)
        X = np.ascontiguousarray(X)
        _ss_apply(A, B, C, D, _ONES, _ZEROS, X, _NO_ROWS, np.zeros(A.shape[0]), mode, out)
        return out

    def as_operator(self) -> LinearOperator:
        """``K`` as a :class:`~scipy.sparse.linalg.LinearOperator`."""
        size = 2 * self.n
        return LinearOperator((size, size), matvec=self.matvec, rmatvec=self.rmatvec, dtype=np.float64)


_MODE_K, _MODE_KT, _MODE_H = 0, 1, 2
_ONES = np.ones(2)
_ZEROS = np.zeros(2)
_NO_ROWS = np.zeros((0, 2))


def _model_arrays(
    state_space: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    return tuple(np.ascontiguousarray(M, dtype=float) for M in state_space)  # type: ignore[return-value]


@njit(cache=True, inline="always")
def _acc(s, c, x):  # pragma: no cover - compiled
    """Neumaier's compensated ``s + x``: the new sum and the accumulated rounding ``c``."""
    t = s + x
    if abs(s) >= abs(x):
        c += (s - t) + x
    else:
        c += (x - t) + s
    return t, c


@njit(cache=True)
def _ss_apply(A, B, C, D, q, r, x, xa, s0, mode, out):  # pragma: no cover - compiled
    """Products with ``K`` (the model from rest) by its state-space recursion, into ``out`` (n, 2).

    ``mode`` :data:`_MODE_K`: ``out = K x``; :data:`_MODE_KT`: ``out = K^T x``;
    :data:`_MODE_H`: ``out = 2 (K^T diag(q) K x + diag(r) x)``. With ``xa``
    of n rows (else 0) and the start state ``s0`` (else zeros), ``_MODE_H``
    gives the gradient ``2 (K^T diag(q) e + diag(r) x)`` of the washout cost
    instead, ``e = K (x - xa) + f`` the sensation error from ``s0`` (no
    cancellation between ``H x`` and ``c``). The forward
    pass writes ``e_k = C s_k + D x_k`` (``s_{k+1} = A s_k + B x_k``, ``s_0 = 0``),
    the backward pass ``D^T w_k + B^T l_{k+1}`` (``l_k = A^T l_{k+1} + C^T w_k``)
    over the same rows, in place: no buffer but the state. Every sum is
    compensated and the state is carried as ``hi + lo``: plain sums let the
    slow poles and the tilt integrator accumulate rounding coherently (50x the
    FFT product's error at N = 1e5, which an interior-point method then
    leaves in its answer as a dual residual correlated with ``u``).
    """
    n = x.shape[0]
    nx = A.shape[0]
    hi = s0.copy()
    lo = np.zeros(nx)
    new_hi = np.empty(nx)
    new_lo = np.empty(nx)
    diff = xa.shape[0] == n
    if mode != _MODE_KT:
        for k in range(n):
            x0 = x[k, 0] - xa[k, 0] if diff else x[k, 0]
            x1 = x[k, 1] - xa[k, 1] if diff else x[k, 1]
            for i in range(2):
                s, c = _acc(0.0, 0.0, D[i, 0] * x0)
                s, c = _acc(s, c, D[i, 1] * x1)
                for j in range(nx):
                    if C[i, j] != 0.0:
                        s, c = _acc(s, c, C[i, j] * hi[j])
                        c += C[i, j] * lo[j]
                e = s + c
                out[k, i] = e if mode == _MODE_K else q[i] * e
            for i in range(nx):
                s, c = _acc(0.0, 0.0, B[i, 0] * x0)
                s, c = _acc(s, c, B[i, 1] * x1)
                for j in range(nx):
                    if A[i, j] != 0.0:
                        s, c = _acc(s, c, A[i, j] * hi[j])
                        c += A[i, j] * lo[j]
                t = s + c
                new_hi[i] = t
                new_lo[i] = c - (t - s)
            hi[:] = new_hi
            lo[:] = new_lo
        if mode == _MODE_K:
            return
        hi[:] = 0.0
        lo[:] = 0.0
    for k in range(n - 1, -1, -1):
        if mode == _MODE_KT:
            w0 = x[k, 0]
            w1 = x[k, 1]
        else:
            w0 = out[k, 0]
            w1 = out[k, 1]
        for j in range(2):
            s, c = _acc(0.0, 0.0, D[0, j] * w0)
            s, c = _acc(s, c, D[1, j] * w1)
            for i in range(nx):
                if B[i, j] != 0.0:
                    s, c = _acc(s, c, B[i, j] * hi[i])
                    c += B[i, j] * lo[i]
            g = s + c
            out[k, j] = g if mode == _MODE_KT else 2.0 * (g + r[j] * x[k, j])
        for j in range(nx):
            s, c = _acc(0.0, 0.0, C[0, j] * w0)
            s, c = _acc(s, c, C[1, j] * w1)
            for i in range(nx):
                if A[i, j] != 0.0:
                    s, c = _acc(s, c, A[i, j] * hi[i])
                    c += A[i, j] * lo[i]
            t = s + c
            new_hi[j] = t
            new_lo[j] = c - (t - s)
        hi[:] = new_hi
        lo[:] = new_lo


def state_space_hessian(op: OperatorQP, x: FloatArray, out: FloatArray | None = None) -> FloatArray:
    """``H x = 2 (K^T Q_e K + R_s) x`` of the operator form by the state-space recursion.

    The same matrix as ``op.H`` (to rounding) in O(N) time with no FFT
    buffer: ``out`` (n, 2) is the only array written.

    Parameters
    ----------
    op
        The operator form.
    x
        The input, interleaved (2n,) or (n, 2).
    out
        Where to write ``H x``, shape (n, 2); a new array if omitted.

    Returns
    -------
    numpy.ndarray
        ``H x`` of shape (n, 2).
    """
    X = np.ascontiguousarray(np.asarray(x, dtype=float).reshape(op.n_samples, 2))
    if out is None:
        out = np.empty((op.n_samples, 2))
    A, B, C, D = _model_arrays(op.state_space)
    _ss_apply(A, B, C, D, op.Q, op.R, X, _NO_ROWS, np.zeros(A.shape[0]), _MODE_H, out)
    return out


def state_space_gradient(op: OperatorQP, x: FloatArray, out: FloatArray | None = None) -> FloatArray:
    """``H x + c``, the gradient of the washout cost, by the state-space recursion.

    Computed as ``2 K^T Q_e e + 2 R_s x`` from the sensation error
    ``e = K (x - u_a) + f`` itself (``f`` the free response of a window's
    initial vestibular state), compensated: no cancellation between ``H x``
    and ``c``, whose sum is small where both are large. Accurate to about
    the FFT product's rounding (the operator form's ``c`` carries that
    rounding; this gradient does not).

    Parameters
    ----------
    op
        The operator form.
    x
        The input, interleaved (2n,) or (n, 2).
    out
        Where to write the gradient, shape (n, 2); a new array if omitted.

    Returns
    -------
    numpy.ndarray
        ``H x + c`` of shape (n, 2).
    """
    n = op.n_samples
    X = np.ascontiguousarray(np.asarray(x, dtype=float).reshape(n, 2))
    if out is None:
        out = np.empty((n, 2))
    A, B, C, D = _model_arrays(op.state_space)
    s0 = np.zeros(A.shape[0]) if op.x0 is None else np.ascontiguousarray(op.x0, dtype=float)
    ua = np.ascontiguousarray(np.asarray(op.u_a, dtype=float).reshape(n, 2))
    _ss_apply(A, B, C, D, op.Q, op.R, X, ua, s0, _MODE_H, out)
    return out


def sensation_error(
    state_space: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    x: FloatArray,
    u_a: FloatArray,
    x0: FloatArray | None = None,
) -> FloatArray:
    """The sensation error ``e = K (x - u_a) + f`` (n, 2) by the compensated state-space recursion.

    ``f`` is the free response of the initial vestibular error state ``x0`` (``None``: at rest);
    ``x`` and ``u_a`` are (n, 2). The forward pass of :func:`state_space_gradient`'s recursion.
    """
    A, B, C, D = _model_arrays(state_space)
    X = np.ascontiguousarray(x, dtype=float)
    ua = np.ascontiguousarray(u_a, dtype=float)
    s0 = np.zeros(A.shape[0]) if x0 is None else np.ascontiguousarray(x0, dtype=float)
    out = np.empty(X.shape)
    _ss_apply(A, B, C, D, _ONES, _ZEROS, X, ua, s0, _MODE_K, out)
    return out


def _cumsum_strict(x: FloatArray) -> FloatArray:
    """``y(k) = sum_{j<k} x(j)`` along axis 0."""
    y = np.zeros_like(x)
    np.cumsum(x[:-1], axis=0, out=y[1:])
    return y


def _rcumsum_strict(y: FloatArray) -> FloatArray:
    """Adjoint of :func:`_cumsum_strict`: ``x(j) = sum_{k>j} y(k)``."""
    x = np.zeros_like(y)
    x[:-1] = np.cumsum(y[:0:-1], axis=0)[::-1]
    return x


def cumsum_operator(n: int, dt: float) -> LinearOperator:
    """``M`` on interleaved vectors: ``[theta(k), v(k)] = dt sum_{j<k} [theta_dot(j), a_x(j)]``."""

    def matvec(x: FloatArray) -> FloatArray:
        return (dt * _cumsum_strict(np.asarray(x, dtype=float).reshape(n, 2))).reshape(-1)

    def rmatvec(y: FloatArray) -> FloatArray:
        return (dt * _rcumsum_strict(np.asarray(y, dtype=float).reshape(n, 2))).reshape(-1)

    return LinearOperator((2 * n, 2 * n), matvec=matvec, rmatvec=rmatvec, dtype=np.float64)


def displacement_operator(n: int, dt: float) -> LinearOperator:
    """``L`` on the a_x channel: ``d(k) = dt^2/2 sum_{j<k} (2(k-j)-1) a_x(j)``, O(n)."""

    def matvec(a: FloatArray) -> FloatArray:
        a = np.asarray(a, dtype=float).reshape(-1)
        v = dt * _cumsum_strict(a)
        return _cumsum_strict(dt * v + 0.5 * dt**2 * a)

    def rmatvec(y: FloatArray) -> FloatArray:
        w = _rcumsum_strict(np.asarray(y, dtype=float).reshape(-1))
        return dt * _rcumsum_strict(dt * w) + 0.5 * dt**2 * w

    return LinearOperator((n, n), matvec=matvec, rmatvec=rmatvec, dtype=np.float64)


@dataclass(frozen=True, eq=False, kw_only=True)
class OperatorData:
    """What every operator form of the washout QP holds, with or without its operators.

    The base of :class:`OperatorQP` (the operators ``K, H, M, L, F`` and the FFT
    buffer besides) and of the receding horizon's window form
    (:class:`qpwash.solvers.ipm.session.WindowForm`, built in O(n) without them).

    Attributes
    ----------
    c, constant
        Linear term and constant of the cost.
    lim
        The five limits (theta_dot, a_x, theta, v, d); ``g`` is built from them.
    Q, R
        The diagonal weights (2,) on the sensation error and the input.
    u_a
        The ride's input (N+1, 2).
    n_samples, dt
        Samples and sampling interval [s].
    state_space
        The discrete model ``(A, B, C, D)`` whose Markov parameters generate
        ``K`` (structured solvers build exact preconditioners from it).
    p0
        The platform state ``(theta, v, d)`` at the first sample (``None``: at rest).
    terminal
        Whether the window has the terminal rows (``theta``, ``d`` inside their
        limits and ``v = 0`` after the last input).
    x0
        A window's initial vestibular error state (its free response is in
        ``c``), or ``None`` from rest.
    """

    c: FloatArray
    constant: float
    lim: FloatArray
    Q: FloatArray
    R: FloatArray
    u_a: FloatArray
    n_samples: int
    dt: float
    state_space: tuple[FloatArray, FloatArray, FloatArray, FloatArray]
    p0: FloatArray | None = None
    terminal: bool = False
    x0: FloatArray | None = None

    form = "operator"

    @property
    def at_rest(self) -> bool:
        """Whether the platform starts at rest with no terminal condition."""
        return self.p0 is None and not self.terminal

    @property
    def start(self) -> FloatArray:
        """The platform state ``(theta, v, d)`` at the first sample (zeros at rest)."""
        return np.zeros(3) if self.p0 is None else np.asarray(self.p0, dtype=float)

    @property
    def n_var(self) -> int:
        """Number of decision variables."""
        return 2 * self.n_samples

    @property
    def g_rows(self) -> NDArray[np.int64]:
        """The rows of the standard view's ``G``: ``F[4n:]`` (6n), then the 4 terminal rows if any."""
        return np.arange(6 * self.n_samples + (4 if self.terminal else 0), dtype=np.int64)

    def to_inputs(self, x: FloatArray) -> FloatArray:
        """Simulator input ``u_s`` (N+1, 2) from the solution vector."""
        return np.asarray(x, dtype=float).reshape(self.n_samples, 2)

    def limit_multipliers(
        self, y: FloatArray | None, z: FloatArray | None, z_box: FloatArray | None
    ) -> FloatArray | None:
        """Signed multipliers (N+1, 5) on the physical limit rows (``z`` on ``F[4n:]``, ``z_box``).

        With a terminal condition ``z`` has the 4 terminal rows after the 6n
        rows and ``y`` the multiplier of ``v = 0``; the result then has one
        more row, the platform state after the last input (as the condensed form's).
        """
        if z is None or z_box is None or (self.terminal and y is None):
            return None
        n = self.n_samples
        z = np.asarray(z, dtype=float)
        if not self.terminal:
            return from_rows(z[: 6 * n], z_box, n)
        assert y is not None
        return from_terminal_rows(z, z_box, y, n)


@dataclass(frozen=True, eq=False, kw_only=True)
class OperatorQP(OperatorData):
    """The washout QP as operators: ``min 1/2 x'Hx + c'x + constant  s.t.  F x <= g``.

    The data of :class:`OperatorData` and:

    Attributes
    ----------
    K, H, M, L, F
        :class:`~scipy.sparse.linalg.LinearOperator` (``L`` acts on the a_x channel).
    toeplitz
        The FFT product object behind ``K``.

    The properties ``Qe`` and ``Rs`` tile ``Q`` and ``R`` to length 2(N+1) on
    demand (not stored: O(1) memory).
    """

    K: LinearOperator
    H: LinearOperator
    M: LinearOperator
    L: LinearOperator
    F: LinearOperator
    toeplitz: ToeplitzFFT

    def offsets(self) -> FloatArray:
        """The free motion of ``(theta, v, d)`` from ``p0`` at ``k = 0..n`` (n+1, 3), as the problem's."""
        theta0, v0, d0 = self.start
        k = np.arange(self.n_samples + 1, dtype=float)
        return np.column_stack([np.full(k.size, theta0), np.full(k.size, v0), d0 + k * self.dt * v0])

    def terminal_rows(self) -> FloatArray:
        """Rows (3, 2n): ``theta``, ``v``, ``d`` after the last input as linear functions of ``x``.

        Their values are ``rows @ x + offsets()[n]`` (the condensed form's ``r_theta``, ``r_v``, ``r_d``).
        """
        n, dt = self.n_samples, self.dt
        rows = np.zeros((3, 2 * n))
        rows[0, 0::2] = dt
        rows[1, 1::2] = dt
        rows[2, 1::2] = 0.5 * dt**2 * (2 * (n - np.arange(n)) - 1)
        return rows

    @property
    def A_eq(self) -> FloatArray | None:
        """With a terminal condition, the row ``v(after the last input) = 0`` (1, 2n); else ``None``."""
        return self.terminal_rows()[1:2] if self.terminal else None

    @property
    def b_eq(self) -> FloatArray | None:
        """Right-hand side of :attr:`A_eq` (``-v0``), or ``None``."""
        return np.array([-self.start[1]]) if self.terminal else None

    def h_rows(self) -> FloatArray:
        """The limits of the standard view's rows ``G`` (:attr:`g_rows`), less the free motion from ``p0``."""
        n, lim = self.n_samples, self.lim
        h = np.empty(6 * n + (4 if self.terminal else 0))
        h[: 4 * n].reshape(2 * n, 2)[:] = lim[[2, 3]]
        h[4 * n : 6 * n] = lim[4]
        if self.p0 is not None:
            off = self.offsets()
            h[: 2 * n].reshape(n, 2)[:] -= off[:n, :2]
            h[2 * n : 4 * n].reshape(n, 2)[:] += off[:n, :2]
            h[4 * n : 5 * n] -= off[:n, 2]
            h[5 * n : 6 * n] += off[:n, 2]
        if self.terminal:
            end = self.offsets()[n]
            h[6 * n :] = [lim[2] - end[0], lim[2] + end[0], lim[4] - end[2], lim[4] + end[2]]
        return h

    @property
    def Qe(self) -> FloatArray:
        """Error weights tiled to length 2(N+1)."""
        return np.tile(self.Q, self.n_samples)

    @property
    def Rs(self) -> FloatArray:
        """Input weights tiled to length 2(N+1)."""
        return np.tile(self.R, self.n_samples)

    @property
    def g(self) -> FloatArray:
        """Right-hand side of ``F x <= g`` (Eq. 15), length 10 (N+1)."""
        n, lim = self.n_samples, self.lim
        g1 = np.tile(lim[[0, 1]], n)
        g2 = np.tile(lim[[2, 3]], n)
        g3 = np.full(n, lim[4])
        return np.concatenate([g1, g1, g2, g2, g3, g3])

    @property
    def lb(self) -> FloatArray:
        """Lower bounds on x (the ``-I`` rows of F)."""
        return -np.tile(self.lim[[0, 1]], self.n_samples)

    @property
    def ub(self) -> FloatArray:
        """Upper bounds on x (the ``I`` rows of F)."""
        return np.tile(self.lim[[0, 1]], self.n_samples)

    def from_inputs(self, u: FloatArray) -> FloatArray:
        """Solution vector of a simulator input ``u_s`` (N+1, 2) (the inverse of :meth:`to_inputs`)."""
        return np.ascontiguousarray(u, dtype=float).reshape(-1)

    def objective(self, x: FloatArray) -> float:
        """QP objective including the constant (equals J)."""
        return float(0.5 * x @ self.H.matvec(x) + self.c @ x + self.constant)

    def form_multipliers(self, lam: FloatArray) -> dict[str, FloatArray | None]:
        """The form's ``y, z, z_box`` for signed limit multipliers (the inverse map)."""
        n = self.n_samples
        z6, z_box = to_rows(lam[:n])
        if not self.terminal:
            return {"y": None, "z": z6, "z_box": z_box}
        t = lam[n]
        z4 = np.array([max(t[2], 0.0), max(-t[2], 0.0), max(t[4], 0.0), max(-t[4], 0.0)])
        return {"y": np.array([t[3]]), "z": np.concatenate([z6, z4]), "z_box": z_box}


def operator_form(problem: WashoutProblem, *, workers: int | None = None) -> OperatorQP:
    """Build the matrix-free QP in O(N log N) time and O(N) memory.

    A window is accepted whole: the free response of an initial vestibular
    error state enters ``c``; an initial platform state and a terminal
    condition are kept (``p0``, ``terminal``) and enter only the limits of
    the rows (:meth:`OperatorQP.h_rows`), not ``F``.
    """
    n, dt = problem.n, problem.dt
    model = problem.model
    T = ToeplitzFFT(
        model.markov_parameters(n), workers=workers, state_space=(model.A, model.B, model.C, model.D)
    )
    K = T.as_operator()
    Q = np.asarray(problem.Q, dtype=float).copy()
    R = np.asarray(problem.R, dtype=float).copy()

    def h_matvec(x: FloatArray) -> FloatArray:
        x2 = np.asarray(x, dtype=float).reshape(n, 2)
        if T.released:
            out = np.empty((n, 2))
            A, B, C, D = _model_arrays(T.state_space)  # type: ignore[arg-type]
            X = np.ascontiguousarray(x2)
            _ss_apply(A, B, C, D, Q, R, X, _NO_ROWS, np.zeros(A.shape[0]), _MODE_H, out)
            return out.reshape(-1)
        y = T.matvec(x2.reshape(-1)).reshape(n, 2)
        y *= Q
        out = T.rmatvec(y.reshape(-1)).reshape(n, 2)
        del y
        for j in range(2):
            out[:, j] += R[j] * x2[:, j]
        out *= 2.0
        return out.reshape(-1)

    size = 2 * n
    H = LinearOperator((size, size), matvec=h_matvec, rmatvec=h_matvec, dtype=np.float64)
    ua = problem.u_a.reshape(-1)
    QKua = T.matvec(ua).reshape(n, 2)
    if problem.x0 is not None:  # e = K (u - u_a) + f: the free response enters as -f
        QKua -= problem.free_response()
    constant = float(np.sum(QKua**2 @ Q))
    QKua *= Q
    c = T.rmatvec(QKua.reshape(-1))
    del QKua
    c *= -2.0
    M = cumsum_operator(n, dt)
    L = displacement_operator(n, dt)

    def f_matvec(x: FloatArray) -> FloatArray:
        x = np.asarray(x, dtype=float).reshape(-1)
        mx = M.matvec(x)
        lx = L.matvec(x[1::2])
        return np.concatenate([x, -x, mx, -mx, lx, -lx])

    def f_rmatvec(y: FloatArray) -> FloatArray:
        y = np.asarray(y, dtype=float).reshape(-1)
        s = 2 * n
        out = y[:s] - y[s : 2 * s] + M.rmatvec(y[2 * s : 3 * s] - y[3 * s : 4 * s])
        out[1::2] += L.rmatvec(y[4 * s : 4 * s + n] - y[4 * s + n :])
        return out

    F = LinearOperator((10 * n, size), matvec=f_matvec, rmatvec=f_rmatvec, dtype=np.float64)
    return OperatorQP(
        K=K,
        H=H,
        M=M,
        L=L,
        F=F,
        toeplitz=T,
        c=c,
        constant=constant,
        lim=problem.limit_vector(),
        Q=Q,
        R=R,
        u_a=ua,
        n_samples=n,
        dt=dt,
        state_space=(model.A, model.B, model.C, model.D),
        p0=None if problem.p0 is None else np.asarray(problem.p0, dtype=float).copy(),
        terminal=bool(problem.terminal),
        x0=None if problem.x0 is None else np.asarray(problem.x0, dtype=float).copy(),
    )
