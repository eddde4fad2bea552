"""Batched DOP853 integration of the contact chains' equations of motion (Eq. 24).

Eq. (24), the oscillator of Eq. (27) and the chains about their equilibrium (the backbone
check) are all of one form: independent systems

    m ẍ + c ⊙ ẋ + K x + q ⊙ x² + g ⊙ x³ = F

with a scalar mass m, a stiffness matrix K, diagonal damping c, quadratic q and cubic g
springs and a constant load F. :func:`integrate_oscillators` integrates several of them at
once by the algorithm of scipy's ``solve_ivp(method="DOP853", t_eval=...)``: the same
Dormand-Prince 8(5,3) tableau (read from scipy), step-size control and 7th-order dense
output. For one system its steps and results are scipy's (to rounding). For several, the
systems share each step, whose size the most demanding one sets, and every system meets
its own tolerance (its own RMS error norm) at every step.

Why not ``solve_ivp`` itself: for systems of a few masses its per-step overhead is several
times the cost of the equations (about 10 000 steps per 60 s record), and it integrates one
system at a time. Here a step is a few numpy calls on one flat state, whatever the number of
systems, so that Table 1 (four chain counts), its control runs and a coupling sweep cost
about what one chain count did.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from estimator.exceptions import ModelError

logger = logging.getLogger(__name__)

__all__ = ["PolynomialOscillator", "integrate_oscillators"]

# Step-size control of scipy.integrate's explicit Runge-Kutta solvers (Hairer, Norsett &
# Wanner, Solving ODEs I, Sec. II.4).
_SAFETY = 0.9
_MIN_FACTOR = 0.2
_MAX_FACTOR = 10.0


@dataclass(frozen=True)
class PolynomialOscillator:
    """One system ``m ẍ + c ⊙ ẋ + K x + q ⊙ x² + g ⊙ x³ = F`` of ``n`` degrees of freedom.

    ``mass_kg`` is m (kg, every degree of freedom), ``stiffness_N_per_m`` K (n x n, N/m),
    ``damping_N_s_per_m`` the diagonal of C (N s/m), ``quadratic_N_per_m2`` q (N/m²),
    ``cubic_N_per_m3`` g (N/m³) and ``load_N`` F (N), each of length n.
    """

    mass_kg: float
    stiffness_N_per_m: np.ndarray
    damping_N_s_per_m: np.ndarray
    quadratic_N_per_m2: np.ndarray
    cubic_N_per_m3: np.ndarray
    load_N: np.ndarray

    @property
    def n_dof(self) -> int:
        """Number of degrees of freedom n."""
        return int(np.shape(self.load_N)[0])


class _Batch:
    """The systems as one flat first-order state, and its right-hand side.

    The state holds ``x`` then ``ẋ`` of every system, the displacements that carry a
    nonlinear spring first, and a last component fixed at 1 that carries the load through
    the linear operator. The right-hand side is then one matrix product plus the polynomial
    springs on one contiguous slice: a handful of numpy calls whatever the number of systems.
    """

    def __init__(self, systems: Sequence[PolynomialOscillator]):
        self.n_systems = len(systems)
        sizes = [s.n_dof for s in systems]
        owner = np.repeat(np.arange(self.n_systems), sizes)
        nonlinear = np.concatenate([(np.asarray(s.cubic_N_per_m3) != 0)
                                    | (np.asarray(s.quadratic_N_per_m2) != 0)
                                    for s in systems])
        n_x = owner.size
        self.n_x = n_x
        self.n_nonlinear = int(np.count_nonzero(nonlinear))
        # Position in x of each (system, dof), numbered system by system: nonlinear first.
        self.position = np.empty(n_x, dtype=int)
        self.position[np.argsort(~nonlinear, kind="stable")] = np.arange(n_x)
        self.first = np.cumsum([0, *sizes])
        size = 2 * n_x + 1
        self.size = size
        linear = np.zeros((size, size))
        linear[np.arange(n_x), n_x + np.arange(n_x)] = 1.0           # d x / dt = ẋ
        quadratic = np.zeros(n_x)
        cubic = np.zeros(n_x)
        for i, s in enumerate(systems):
            rows = self.position[self.first[i]:self.first[i + 1]]
            inverse_mass = 1.0 / s.mass_kg
            linear[np.ix_(n_x + rows, rows)] = -np.asarray(s.stiffness_N_per_m) * inverse_mass
            linear[n_x + rows, n_x + rows] = -np.asarray(s.damping_N_s_per_m) * inverse_mass
            linear[n_x + rows, -1] = np.asarray(s.load_N) * inverse_mass   # times the 1
            quadratic[rows] = np.asarray(s.quadratic_N_per_m2) * inverse_mass
            cubic[rows] = np.asarray(s.cubic_N_per_m3) * inverse_mass
        self.linear = linear
        p = self.n_nonlinear
        self.cubic = cubic[:p]
        self.quadratic = quadratic[:p] if np.any(quadratic) else None
        self.spring_rows = slice(n_x, n_x + p)
        # Which system each component belongs to (none for the constant), for the norms.
        state_owner = np.full(size, -1)
        state_owner[self.position] = owner
        state_owner[n_x + self.position] = owner
        self.membership = (state_owner[None, :] == np.arange(self.n_systems)[:, None]
                           ).astype(float).T
        self.n_components = self.membership.sum(axis=0)

    def rhs(self, y: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Time derivative into ``out``: ``[ẋ; (F - C ẋ - K x - q x² - g x³) / m; 0]``."""
        np.dot(self.linear, y, out=out)
        x = y[:self.n_nonlinear]
        spring = self.cubic * x                     # (g x + q) x x
        if self.quadratic is not None:
            spring += self.quadratic
        spring *= x
        spring *= x
        out[self.spring_rows] -= spring
        return out

    def pack(self, states: Sequence[np.ndarray]) -> np.ndarray:
        """State vector from each system's ``[x; ẋ]``."""
        y = np.zeros(self.size)
        y[-1] = 1.0
        for i, state in enumerate(states):
            rows = self.position[self.first[i]:self.first[i + 1]]
            y[rows] = state[:rows.size]
            y[self.n_x + rows] = state[rows.size:]
        return y

    def unpack(self, states: np.ndarray) -> list[np.ndarray]:
        """Each system's ``[x; ẋ]`` (rows) from state vectors (columns)."""
        out = []
        for i in range(self.n_systems):
            rows = self.position[self.first[i]:self.first[i + 1]]
            out.append(np.concatenate((states[rows], states[self.n_x + rows])))
        return out

    def rms_norms(self, values: np.ndarray) -> np.ndarray:
        """RMS norm of each system's components of a state-shaped array."""
        return np.sqrt(np.square(values) @ self.membership / self.n_components)


def _initial_step(batch: _Batch, y0, f0, t_bound: float, order: int, rtol: float,
                  atol: float) -> float:
    """First step (s): Hairer-Norsett-Wanner's rule (scipy's) per system, the smallest."""
    scale = atol + np.abs(y0) * rtol
    d0 = batch.rms_norms(y0 / scale)
    d1 = batch.rms_norms(f0 / scale)
    with np.errstate(divide="ignore", invalid="ignore"):
        h0 = np.where((d0 < 1e-5) | (d1 < 1e-5), 1e-6, 0.01 * d0 / d1)
    h0 = np.minimum(h0, t_bound)
    # One trial evaluation, each system at its own h0 (the constant stays 1: f0 is 0 there).
    f1 = batch.rhs(y0 + (batch.membership @ h0) * f0, np.empty_like(y0))
    d2 = batch.rms_norms((f1 - f0) / scale) / h0
    with np.errstate(divide="ignore"):
        h1 = np.where((d1 <= 1e-15) & (d2 <= 1e-15), np.maximum(1e-6, h0 * 1e-3),
                      (0.01 / np.maximum(d1, d2)) ** (1.0 / (order + 1)))
    return float(np.min(np.minimum(np.minimum(100.0 * h0, h1), t_bound)))


def _dense_weights(x: np.ndarray, h: float) -> np.ndarray:
    """Weights of ``[Δy, f, f_new, D K]`` in DOP853's dense output at step fractions x.

    scipy's interpolant ``y + x (F0 + (1-x) (F1 + x (F2 + (1-x) (F3 + ...))))`` with
    ``F0 = Δy``, ``F1 = h f - Δy``, ``F2 = 2 Δy - h (f + f_new)`` and ``F3.. = h D K``,
    written as one weighted sum; shape ``(len(x), 7)``.
    """
    rows = []
    for u in x.tolist():
        p = u * (1.0 - u)
        w0, w1, w2, w3 = u, p, u * p, p * p
        rows.append((w0 - w1 + 2.0 * w2, h * (w1 - w2), -h * w2, h * w3, h * u * w3,
                     h * p * w3, h * u * p * w3))
    return np.array(rows)


def integrate_oscillators(systems: Sequence[PolynomialOscillator],
                          initial_states: Sequence[np.ndarray], time_s: np.ndarray, *,
                          rtol: float, atol: float) -> tuple[list[np.ndarray], int]:
    """Integrate independent :class:`PolynomialOscillator` systems from t = 0 together.

    Parameters
    ----------
    systems : sequence of PolynomialOscillator
        The systems (any sizes, at least one).
    initial_states : sequence of ndarray
        ``[x (m), ẋ (m/s)]`` of each system at t = 0, length ``2 n``.
    time_s : ndarray
        Increasing output times (s), the first one 0.
    rtol, atol : float
        Relative (dimensionless) and absolute (m, m/s) tolerances, which every system meets
        as ``solve_ivp`` would make it meet them alone.

    Returns
    -------
    states : list of ndarray, shape (2 n, n_times)
        ``[x; ẋ]`` of each system at ``time_s`` (as ``solve_ivp(...).y``).
    n_rhs_evaluations : int
        Evaluations of the right-hand side (of all systems at once).

    Raises
    ------
    ModelError
        No system, a missing initial state, or a step size that falls below the
        resolution of t (a runaway response).
    """
    from scipy.integrate import DOP853  # the tableau: one reference, scipy's

    if not systems or len(initial_states) != len(systems):
        raise ModelError("integrate_oscillators needs one initial state per system")
    n_stages = DOP853.n_stages                      # 12; stage 13 is f_new (FSAL)
    n_all = DOP853.D.shape[1]                       # 16 with the dense-output stages
    # Row s: coefficients of [y, K_0, ..., K_15] for stage s (y's is 1, the K's get h).
    a = np.zeros((n_all, n_all))
    a[:n_stages, :n_stages] = DOP853.A
    a[n_stages] = np.r_[DOP853.B, 0.0, 0.0, 0.0, 0.0]   # y_new
    a[n_stages + 1:] = DOP853.A_EXTRA
    errors = np.vstack((DOP853.E5, DOP853.E3))      # 5th- and 3rd-order error estimates
    d = DOP853.D
    exponent = -1.0 / (DOP853.error_estimator_order + 1)

    batch = _Batch(systems)
    time = np.asarray(time_s, dtype=float)
    t_bound = float(time[-1])
    out = np.empty((time.size, batch.size))
    # work[0] = y, work[1 + s] = K_s: a stage's state is one product with a coefficient row.
    work = np.zeros((1 + n_all, batch.size))
    y = work[0]
    y[:] = batch.pack(initial_states)
    stages = work[1:]
    coefficients = np.zeros(1 + n_all)
    coefficients[0] = 1.0
    stage_state = np.empty(batch.size)
    dense = np.empty((7, batch.size))
    f = batch.rhs(y, np.empty(batch.size))
    h_abs = _initial_step(batch, y, f, t_bound, DOP853.error_estimator_order, rtol, atol)
    nfev = 2
    t = 0.0
    next_out = 0
    while True:
        min_step = 10.0 * abs(np.nextafter(t, np.inf) - t)
        h_abs = max(h_abs, min_step)
        rejected = False
        while True:    # attempts until one step is accepted
            if h_abs < min_step:
                raise ModelError(f"integration failed at t = {t:.6g} s: the step size fell "
                                 "below the resolution of t (runaway amplitudes?)")
            t_new = min(t + h_abs, t_bound)
            h = t_new - t
            h_abs = abs(h)
            ha = h * a
            stages[0] = f
            for s in range(1, n_stages + 1):        # stages 1-11, then y_new and f_new
                coefficients[1:s + 1] = ha[s, :s]
                np.dot(coefficients[:s + 1], work[:s + 1], out=stage_state)
                batch.rhs(stage_state, out=stages[s])
            y_new = stage_state.copy()
            f_new = stages[n_stages]
            nfev += n_stages
            scale = np.maximum(np.abs(y), np.abs(y_new))
            scale *= rtol
            scale += atol
            err = np.dot(errors, stages[:n_stages + 1])
            err /= scale
            err5, err3 = np.square(err) @ batch.membership
            denominator = err5 + 0.01 * err3
            with np.errstate(invalid="ignore", divide="ignore"):
                norms = h_abs * err5 / np.sqrt(denominator * batch.n_components)
            norms[denominator == 0] = 0.0
            error_norm = float(np.max(norms))
            if error_norm < 1.0:                    # NaN (a runaway) is rejected too
                factor = _MAX_FACTOR if error_norm == 0.0 else \
                    min(_MAX_FACTOR, _SAFETY * error_norm ** exponent)
                if rejected:
                    factor = min(1.0, factor)
                h_abs *= factor
                break
            h_abs *= _MIN_FACTOR if math.isnan(error_norm) else \
                max(_MIN_FACTOR, _SAFETY * error_norm ** exponent)
            rejected = True
        last = int(np.searchsorted(time, t_new, side="right"))
        if last > next_out:
            # DOP853's 7th-order dense output at the output times inside the step.
            for s in range(n_stages + 1, n_all):
                coefficients[1:s + 1] = ha[s, :s]
                np.dot(coefficients[:s + 1], work[:s + 1], out=stage_state)
                batch.rhs(stage_state, out=stages[s])
            nfev += n_all - n_stages - 1
            np.subtract(y_new, y, out=dense[0])
            dense[1] = f
            dense[2] = f_new
            np.dot(d, stages, out=dense[3:])
            block = out[next_out:last]
            np.dot(_dense_weights((time[next_out:last] - t) / h, h), dense, out=block)
            block += y
            next_out = last
        t = t_new
        y[:] = y_new
        f = f_new.copy()
        if t >= t_bound:
            break
    return batch.unpack(out.T), nfev
