"""Fast, exact-enough modal predictions at fixed training tensions, for fitting and sampling.

Why a table, and why in ln k_n
------------------------------
With c_u and c_theta fixed, Eq. (21) makes k_u = c_u k_n and k_theta = c_theta k_n, so at a
given nondimensional tension p the undamped modes depend on the single number k_n
(Eq. 20). For every unique training tension p_j the natural frequency w and the boundary
integrals b_u, b_theta of :mod:`estimator.model.beam` are tabulated once, by
:func:`estimator.model.beam.solve_modes_many`, as functions of s = ln k_n on a uniform grid, and
then evaluated for any c1..c4 by cubic-spline interpolation (microseconds instead of the
~0.3 ms per tension of a direct solve).

- ln w, ln b_u and ln b_theta are smooth in s: towards the free limit (k -> 0) the lowest
  mode is the spring-supported translation, w^2 ~ 2 c_u k_n, so ln w is linear in s;
  towards the clamped limit (k -> inf) w tends to a constant and b_u, b_theta decay like
  powers of 1/k_n, again linear in s. Outside the tabulated s range the table therefore
  extrapolates linearly, which is the correct asymptote at both ends.
- The damping of Eq. (19) with Eq. (23), d_u = cbar_u k_u and d_theta = cbar_theta k_theta,
  is then evaluated in closed form from w, b_u and b_theta.

The test suite checks the table against the direct solve (relative error in f <= 1e-6).
If c_u or c_theta is a free parameter the table cannot be used; :class:`DirectEvaluator`
solves the beam every time (slow: seconds per least-squares iteration).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.interpolate import CubicSpline

from estimator.exceptions import CalibrationError
from estimator.model.beam import damping_ratio_eq19, solve_modes_many
from estimator.model.bolt import normal_stiffness

__all__ = ["ModalTable", "DirectEvaluator", "modal_quantities", "damping_ratio",
           "modal_table"]


_S_MIN = math.log(1e-8)  # below this the lowest mode is rigid-like to double precision
_S_MAX = math.log(1e12)  # above this the ends are clamped to ~1e-12 relative
# Grid step in s = ln k_n: max relative error 1.5e-7 in f and 8e-7 in b_u over k_n 1e-2..1e8
# (0.1 gives 3e-8, 0.2 gives 5e-7; error ~ step^4): well under the 1e-6 the tests allow and
# the 1e-4 tap scatter of a frequency, at 2/3 of the solves of 0.1.
_STEP = 0.15
_TABLE_CACHE: dict = {}  # modal_table(): recent tables by their exact inputs
_TABLE_CACHE_SIZE = 8


def damping_ratio(omega, b_u, b_theta, k_n, c_u, c_theta, cbar_u, cbar_theta, d_e, d_i):
    """Eq. (19) with Eqs. (21), (23): end dampers d_u = cbar_u c_u k_n, d_theta = cbar_theta
    c_theta k_n; every argument nondimensional (Eq. 6). Eq. (19) itself is
    :func:`estimator.model.beam.damping_ratio_eq19`.

    Parameters
    ----------
    omega : array_like
        Nondimensional natural frequency w of the mode (Eq. 16), > 0.
    b_u, b_theta : array_like
        Boundary integrals of the mass-normalised mode shape, dimensionless.
    k_n : array_like
        Nondimensional normal boundary stiffness (Eq. 20).
    c_u, c_theta : float or array_like
        Eq. (21): k_u = c_u k_n, k_theta = c_theta k_n; dimensionless.
    cbar_u, cbar_theta : float or array_like
        Eq. (23): d_u = cbar_u k_u, d_theta = cbar_theta k_theta; dimensionless.
    d_e, d_i : float or array_like
        Nondimensional external and internal damping (Eq. 6).

    Returns
    -------
    ndarray
        Damping ratio zeta, dimensionless, broadcast over the arguments.
    """
    d_u = cbar_u * c_u * k_n  # Eqs. (21), (23)
    d_theta = cbar_theta * c_theta * k_n
    return damping_ratio_eq19(omega, b_u, b_theta, d_u, d_theta, d_e, d_i)


def _param(params: dict, name: str, shape):
    """One coefficient's values (a column per parameter row) broadcast to ``shape``."""
    return np.broadcast_to(np.asarray(params[name], dtype=float).reshape(-1, 1), shape)


class ModalTable:
    """Tabulated w, b_u, b_theta of the lowest ``n_modes`` modes at fixed tensions.

    Parameters
    ----------
    p : array_like, shape (n_p,)
        Unique nondimensional tensions p = N l^2/EI (Eq. 6), > 0.
    c_u, c_theta : float
        Fixed Eq. (21) factors, nondimensional.
    k_range : (array_like, array_like), optional
        Lowest and highest k_n expected at each p (nondimensional); the table covers
        them (clipped to [1e-8, 1e12]) and extrapolates beyond. Default: the whole
        [1e-8, 1e12].
    n_modes : int
        Number of modes tabulated (1 for fitting mode-1 data).
    step : float
        Grid step in s = ln k_n.
    """

    def __init__(self, p, c_u: float, c_theta: float, k_range=None, n_modes: int = 1,
                 step: float = _STEP):
        self.p = np.atleast_1d(np.asarray(p, dtype=float))
        if np.any(self.p <= 0):
            raise CalibrationError("p must be > 0 (the ends are free at zero tension)")
        self.c_u, self.c_theta, self.n_modes = float(c_u), float(c_theta), int(n_modes)
        if k_range is None:
            lo = np.full(self.p.shape, _S_MIN)
            hi = np.full(self.p.shape, _S_MAX)
        else:
            lo = np.clip(np.log(np.broadcast_to(k_range[0], self.p.shape)) - 0.5, _S_MIN,
                         _S_MAX - 1)
            hi = np.clip(np.log(np.broadcast_to(k_range[1], self.p.shape)) + 0.5, lo + 1,
                         _S_MAX)
        n_s = max(8, int(math.ceil(float(np.max(hi - lo)) / step)) + 1)
        self.s0 = lo
        self.h = (hi - lo) / (n_s - 1)
        s = lo[:, None] + self.h[:, None] * np.arange(n_s)[None, :]  # (n_p, n_s)
        k = np.exp(s).ravel()
        sol = solve_modes_many(np.repeat(self.p, n_s), self.c_u * k, self.c_theta * k,
                               n_modes=self.n_modes)
        self.n_s = n_s
        self.n_solves = k.size
        # Per-p splines over a local coordinate t = (s - s0)/h in [0, n_s - 1]: one set of
        # piecewise-cubic coefficients, shape (4, n_s - 1, n_p, n_modes), per quantity.
        t = np.arange(n_s, dtype=float)
        self._coef = {}
        for key in ("omega", "boundary_u", "boundary_theta"):
            y = np.log(np.maximum(sol[key].reshape(self.p.size, n_s, self.n_modes), 1e-300))
            self._coef[key] = CubicSpline(t, np.moveaxis(y, 1, 0), axis=0).c
        # Linear extrapolation slopes at both ends (per unit t).
        self._ends = {}
        for key, c in self._coef.items():
            y0 = c[3, 0]
            d0 = c[2, 0]
            last = c[:, -1]
            y1 = last[0] + last[1] + last[2] + last[3]
            d1 = 3 * last[0] + 2 * last[1] + last[2]
            self._ends[key] = (y0, d0, y1, d1)

    def _interp(self, key: str, s: np.ndarray, j: np.ndarray) -> np.ndarray:
        """ln(quantity) at s (any shape) for tension indices j (same shape), all modes."""
        c = self._coef[key]
        t = (s - self.s0[j]) / self.h[j]
        i = np.clip(np.floor(t).astype(int), 0, self.n_s - 2)
        dt = (t - i)[..., None]
        ci = c[:, i, j]  # (4, ..., n_modes)
        val = ((ci[0] * dt + ci[1]) * dt + ci[2]) * dt + ci[3]
        y0, d0, y1, d1 = (e[j] for e in self._ends[key])
        tt = t[..., None]
        val = np.where(tt < 0, y0 + d0 * tt, val)
        val = np.where(tt > self.n_s - 1, y1 + d1 * (tt - (self.n_s - 1)), val)
        return val

    def evaluate_kn(self, k_n, index=None) -> dict[str, np.ndarray]:
        """w, b_u, b_theta at normal stiffness ``k_n``.

        Parameters
        ----------
        k_n : array_like, shape (..., n_p) or (..., len(index))
            Nondimensional normal stiffness at each tabulated tension (Eq. 20), > 0.
        index : array_like of int, optional
            Which tabulated tension each last-axis entry refers to (default all, in order).

        Returns
        -------
        dict with ``omega``, ``boundary_u``, ``boundary_theta``, each of shape
        ``k_n.shape + (n_modes,)``.
        """
        k_n = np.asarray(k_n, dtype=float)
        j = np.arange(self.p.size) if index is None else np.asarray(index)
        j = np.broadcast_to(j, k_n.shape)
        s = np.log(np.maximum(k_n, 1e-300))
        return {key: np.exp(self._interp(key, s, j)) for key in self._coef}


def modal_table(p, c_u: float, c_theta: float, k_range=None, n_modes: int = 1,
                step: float = _STEP) -> ModalTable:
    """A :class:`ModalTable`, reused when the same inputs were tabulated recently.

    Refits of one data set (multistart, a robust refit, the joint refinement, a Bayesian
    run after the least squares) tabulate the same tensions over the same k_n box; the
    table is a pure function of its inputs and is never modified, so the last
    ``_TABLE_CACHE_SIZE`` tables are kept, keyed by the exact bytes of every input.

    Parameters
    ----------
    p, c_u, c_theta, k_range, n_modes, step
        As :class:`ModalTable` (nondimensional).

    Returns
    -------
    ModalTable
    """
    p = np.atleast_1d(np.asarray(p, dtype=float))
    rng_key = None if k_range is None else tuple(
        np.broadcast_to(np.asarray(r, dtype=float), p.shape).tobytes() for r in k_range)
    key = (p.tobytes(), float(c_u), float(c_theta), rng_key, int(n_modes), float(step))
    table = _TABLE_CACHE.pop(key, None)
    if table is None:
        table = ModalTable(p, c_u, c_theta, k_range=k_range, n_modes=n_modes, step=step)
    _TABLE_CACHE[key] = table  # most recent last
    while len(_TABLE_CACHE) > _TABLE_CACHE_SIZE:
        _TABLE_CACHE.pop(next(iter(_TABLE_CACHE)))
    return table


class DirectEvaluator:
    """Same interface as :class:`ModalTable` but solving the beam every call (slow).

    Used when c_u or c_theta is free; each call costs ~0.3 ms per tension and mode row.
    """

    def __init__(self, p, n_modes: int = 1):
        self.p = np.atleast_1d(np.asarray(p, dtype=float))
        self.n_modes = int(n_modes)

    def evaluate(self, k_u, k_theta) -> dict[str, np.ndarray]:
        """Solve the beam at every training tension for the given end stiffnesses.

        Parameters
        ----------
        k_u, k_theta : array_like
            Nondimensional end stiffnesses (Eq. 21), broadcast against each other and the
            tensions ``p``.

        Returns
        -------
        dict of str to ndarray
            ``omega`` (nondimensional frequency, Eq. 6), ``boundary_u`` and
            ``boundary_theta`` (the boundary integrals of Eq. 19), each of shape
            ``k_u.shape + (n_modes,)``.
        """
        k_u, k_theta = np.broadcast_arrays(np.asarray(k_u, float), np.asarray(k_theta, float))
        pp = np.broadcast_to(self.p, k_u.shape)
        sol = solve_modes_many(pp.ravel(), k_u.ravel(), k_theta.ravel(), n_modes=self.n_modes)
        return {key: sol[key].reshape(k_u.shape + (self.n_modes,))
                for key in ("omega", "boundary_u", "boundary_theta")}


def modal_quantities(params: dict, p, evaluator, index=None):
    """w, zeta (Eq. 19) and k_n at tensions ``p`` for many parameter rows at once.

    Parameters
    ----------
    params : dict of float or array_like (m,)
        All of c1..c4, c_u, c_theta, cbar_u, cbar_theta, d_e, d_i (nondimensional).
    p : ndarray, shape (n_p,)
        The evaluator's tabulated tensions (nondimensional).
    evaluator : ModalTable or DirectEvaluator
    index : ndarray of int, optional
        Not used by the table path beyond selecting tensions; default all.

    Returns
    -------
    omega, zeta : ndarray, shape (m, n_p, n_modes)
        Nondimensional frequency (Eq. 16) and damping ratio (Eq. 19).
    """
    m = max(np.size(params[k]) for k in params)
    shape = (m, p.size)
    kn = normal_stiffness(p[None, :], *(_param(params, c, shape) for c in
                                         ("c1", "c2", "c3", "c4")))  # Eq. (20)
    c_u = _param(params, "c_u", shape)
    c_t = _param(params, "c_theta", shape)
    if isinstance(evaluator, ModalTable):
        q = evaluator.evaluate_kn(kn, index)
    else:
        q = evaluator.evaluate(c_u * kn, c_t * kn)  # Eq. (21)
    omega = q["omega"]

    def ex(a):
        return a[..., None]

    zeta = damping_ratio(omega, q["boundary_u"], q["boundary_theta"], ex(kn), ex(c_u),
                         ex(c_t), ex(_param(params, "cbar_u", shape)),
                         ex(_param(params, "cbar_theta", shape)),
                         ex(_param(params, "d_e", shape)), ex(_param(params, "d_i", shape)))
    return omega, zeta
