"""The axially pre-stressed Euler-Bernoulli beam with end springs and dampers.

Paper Sections 2-4, Eqs. (1)-(19), in nondimensional form (Eq. 6): the bolt is a beam
on x in [0, 1] under tension p, with transverse and rotational springs k_u, k_theta and
dampers d_u, d_theta at both ends, external damping d_e and internal damping d_i.

How the frequency equation (15) is solved, and why it is robust
----------------------------------------------------------------
Both ends carry the same springs, so every mode is either symmetric or antisymmetric
about the midspan. With xi = x - 1/2 each family has a two-function basis,

- symmetric:      cos(alpha xi),  [cosh(beta xi) - cos(alpha xi)] / (alpha^2 + beta^2)
- antisymmetric:  sin(alpha xi)/alpha,
                  [sinh(beta xi)/beta - sin(alpha xi)/alpha] / (alpha^2 + beta^2)

which are linear combinations of Eq. (13). These combinations stay linearly independent
as alpha, beta -> 0 (they tend to 1, xi^2/2 and xi, xi^3/6), so spring-supported
rigid-like modes at tiny frequency are resolved instead of being lost in a degenerate
basis. Every hyperbolic function is divided by cosh(beta/2), so nothing grows like
e^beta and nothing overflows. The boundary condition at x = 1 (the one at x = 0 follows by
symmetry) gives a 2x2 determinant per family; each row is scaled by 1/(1 + k), so k = 0
(free) and k = inf (pinned / clamped / guided) are ordinary cases of the same formula.

The eigenvalues of a beam on non-negative elastic supports are simple (oscillation
theory of Gantmacher and Krein), so within one family the determinant changes sign at
every root. The roots are bracketed on a dense alpha grid (geometric below 1, step
0.05 above) and refined all at once by a vectorised safeguarded secant iteration: a secant
step through the two latest iterates, replaced by the bracket's midpoint whenever it would
leave the sign-change bracket, which shrinks at every step. The two families are then
merged, so near-coincident roots of different symmetry, and mode crossings, never
interfere with each other. Exact zero-frequency rigid-body modes (only possible when
k_u = 0) make the determinant vanish at alpha = 0 itself and are never bracketed. A
spring-supported rigid-like mode with w^2 < 1e-16 is below what the determinant can
resolve in double precision (its O(alpha^2) terms cancel); it is taken from the Rayleigh
quotient of its rigid shape, which is exact to ~1e-16 relative there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from estimator.exceptions import ModelError
from estimator.validation import as_nonnegative, as_positive_int

__all__ = [
    "BeamModes",
    "DampedModes",
    "damping_ratio_eq19",
    "frequency_equation",
    "omega_from_alpha",
    "alpha_from_omega",
    "solve_modes",
    "solve_modes_many",
    "solve_damped_modes",
]

_H = 0.5  # half-length of the beam in nondimensional units (x = 1/2 + xi)
_GRID_STEP = 0.05  # alpha step of the root scan above alpha = 1
_N_QUAD = 48  # Gauss-Legendre nodes for the integrals of Eqs. (18)-(19); exact to ~1e-12
_QX, _QW = np.polynomial.legendre.leggauss(_N_QUAD)
_QX = 0.5 * (_QX + 1.0)  # nodes on [0, 1]
_QW = 0.5 * _QW


# ---------------------------------------------------------------------------
# Stable primitives (all accept real or complex arrays)
# ---------------------------------------------------------------------------
def _small(z) -> np.ndarray:
    """Where |z| < 0.1, the range in which the Taylor series below are used."""
    return np.abs(z) < 0.1


def _piecewise(x, series, direct):
    """``series(x)`` where |x| < 0.1 (Taylor series exact to rounding there), else ``direct``.

    The common all-large and all-small cases skip the other branch (the root search is
    dominated by per-call overhead on short arrays).
    """
    x = np.asarray(x)
    small = _small(x)
    if not small.any():
        return direct(x)
    if small.all():
        return series(x)
    return np.where(small, series(x), direct(np.where(small, 1.0, x)))


def _inv_cosh(Y):
    """1/cosh(Y) without overflow (underflows smoothly to 0)."""
    Y = np.asarray(Y)
    e = np.exp(-Y)
    return 2 * e / (1 + e * e)


def _snc(x):
    """sin(x)/x."""
    return _piecewise(x, lambda z: 1 - z * z / 6 + z**4 / 120 - z**6 / 5040,
                      lambda z: np.sin(z) / z)


def _t3(x):
    """(x - sin x)/x^3, positive and -> 1/6 at 0."""
    return _piecewise(x, lambda z: 1 / 6 - z * z / 120 + z**4 / 5040 - z**6 / 362880,
                      lambda z: (z - np.sin(z)) / z**3)


def _half_sinc2(x):
    """2 (1 - cos x)/x^2 = sinc(x/2)^2, -> 1 at 0."""
    return _snc(np.asarray(x) / 2) ** 2


def _ch(y, Y):
    """cosh(y)/cosh(Y), computed without overflow for |y| <= Re(Y)."""
    y = np.asarray(y)
    ya = np.where(np.real(y) < 0, -y, y)
    return np.exp(ya - Y) * (1 + np.exp(-2 * ya)) / (1 + np.exp(-2 * Y))


def _sh(y, Y):
    """sinh(y)/cosh(Y), without overflow."""
    y = np.asarray(y)
    sgn = np.where(np.real(y) < 0, -1.0, 1.0)
    ya = sgn * y
    return sgn * np.exp(ya - Y) * (1 - np.exp(-2 * ya)) / (1 + np.exp(-2 * Y))


def _shc_over(y, Y):
    """sinh(y)/(y cosh(Y))."""
    inv_e = _inv_cosh(Y)
    return _piecewise(y, lambda z: (1 + z * z / 6 + z**4 / 120 + z**6 / 5040) * inv_e,
                      lambda z: _sh(z, Y) / z)


def _s3_over(y, Y):
    """(sinh y - y)/(y^3 cosh Y), positive and -> 1/(6 cosh Y) at 0."""
    inv_e = _inv_cosh(Y)
    return _piecewise(y, lambda z: (1 / 6 + z * z / 120 + z**4 / 5040 + z**6 / 362880) * inv_e,
                      lambda z: (_sh(z, Y) - z * inv_e) / z**3)


def _half_shc2_over(y, Y):
    """2 (cosh y - 1)/(y^2 cosh Y) = sinhc(y/2)^2 / cosh(Y)."""
    inv_e = _inv_cosh(Y)
    return _piecewise(y, lambda z: (1 + z * z / 12 + z**4 / 360 + z**6 / 20160) * inv_e,
                      lambda z: 2 * (_ch(z, Y) - inv_e) / z**2)


def _weights(alpha, beta):
    """w_a = alpha^2/(alpha^2+beta^2), w_b = beta^2/(alpha^2+beta^2); 1/2 each at 0/0."""
    a2, b2 = alpha * alpha, beta * beta
    s = a2 + b2
    zero = np.abs(s) == 0
    s_safe = np.where(zero, 1.0, s)
    return np.where(zero, 0.5, a2 / s_safe), np.where(zero, 0.5, b2 / s_safe)


def _basis(alpha, beta, xi, family: int):
    """Values of the two basis functions of a symmetry family at ``xi``.

    Returns ``(u, du, ddu, shear)``, each of shape ``(2,) + broadcast shape``, where
    ``shear = u''' - p u'`` (the transverse end force of Eqs. 2 and 4). Every hyperbolic
    term is divided by cosh(beta/2): this scales the second basis function by a positive
    constant, which changes neither the roots nor the normalised mode shapes.
    """
    alpha, beta, xi = np.broadcast_arrays(np.asarray(alpha), np.asarray(beta), np.asarray(xi))
    Y = beta * _H
    wa, wb = _weights(alpha, beta)
    inv_e = _inv_cosh(Y)
    ax, bx = alpha * xi, beta * xi
    ca, sa = np.cos(ax), np.sin(ax)
    xi2, xi3 = xi * xi, xi**3
    if family == 0:  # symmetric
        u1 = ca
        du1 = -alpha * sa
        ddu1 = -alpha**2 * ca
        sh1 = alpha * beta**2 * sa  # alpha (alpha^2 + p) sin
        # [cosh(beta xi) - cos(alpha xi)] / (alpha^2 + beta^2) / cosh(beta/2)
        u2 = 0.5 * xi2 * (wb * _half_shc2_over(bx, Y) + wa * _half_sinc2(ax) * inv_e)
        du2 = xi * (wb * _shc_over(bx, Y) + wa * _snc(ax) * inv_e)
        ddu2 = wb * _ch(bx, Y) + wa * ca * inv_e
        # alpha beta [alpha sinh(beta xi) - beta sin(alpha xi)] / (alpha^2+beta^2) / cosh
        sh2 = alpha**2 * beta**2 * xi3 * (wb * _s3_over(bx, Y) + wa * _t3(ax) * inv_e)
    else:  # antisymmetric
        u1 = xi * _snc(ax)
        du1 = ca
        ddu1 = -alpha * sa
        sh1 = -(beta**2) * ca  # -(alpha^2 + p) cos
        # [sinh(beta xi)/beta - sin(alpha xi)/alpha] / (alpha^2 + beta^2) / cosh
        u2 = xi3 * (wb * _s3_over(bx, Y) + wa * _t3(ax) * inv_e)
        du2 = 0.5 * xi2 * (wb * _half_shc2_over(bx, Y) + wa * _half_sinc2(ax) * inv_e)
        ddu2 = xi * (wb * _shc_over(bx, Y) + wa * _snc(ax) * inv_e)
        sh2 = wa * _ch(bx, Y) + wb * ca * inv_e
    return (np.stack([u1, u2]), np.stack([du1, du2]), np.stack([ddu1, ddu2]),
            np.stack([sh1, sh2]))


def _row_weights(k):
    """(a, b) with a*force_term + b*value_term; scaled by 1/(1+k), and (0, 1) for k = inf."""
    k = np.asarray(k, dtype=float)
    inf = np.isinf(k)
    k_finite = np.where(inf, 0.0, k)
    s = 1.0 + k_finite
    return np.where(inf, 0.0, 1.0 / s), np.where(inf, 1.0, k_finite / s)


def _end_values(alpha, beta, family):
    """:func:`_basis` at the end xi = 1/2, simplified there (the hot path of the root search).

    cosh(beta xi)/cosh(beta/2) = 1 at the end, so the hyperbolic parts reduce to three
    functions of Y = beta/2 that are evaluated without overflow or cancellation.
    ``family`` is 0 (symmetric), 1 (antisymmetric) or ``"both"`` (a pair, sharing the work).
    """
    Y = beta * _H
    inv_e = _inv_cosh(Y)
    a1 = _piecewise(Y, lambda z: 1 - z * z / 3 + 2 * z**4 / 15 - 17 * z**6 / 315,
                    lambda z: np.tanh(z) / z)
    a2 = _piecewise(Y, lambda z: (1 + z * z / 12 + z**4 / 360 + z**6 / 20160) * _inv_cosh(z),
                    lambda z: 2 * (1 - _inv_cosh(z)) / z**2)
    a3 = _piecewise(Y, lambda z: (1 / 6 + z * z / 120 + z**4 / 5040 + z**6 / 362880)
                    * _inv_cosh(z),
                    lambda z: (np.tanh(z) - z * _inv_cosh(z)) / z**3)
    wa, wb = _weights(alpha, beta)
    x = alpha * _H
    c, s = np.cos(x), np.sin(x)
    snc = _snc(x)
    h, h2, h3 = _H, _H * _H, _H**3
    # The three combinations shared by the two families.
    q2 = 0.5 * h2 * (wb * a2 + wa * _half_sinc2(x) * inv_e)
    q1 = h * (wb * a1 + wa * snc * inv_e)
    q3 = h3 * (wb * a3 + wa * _t3(x) * inv_e)
    sym = ((c, q2), (-alpha * s, q1), (-alpha * alpha * c, wb + wa * c * inv_e),
           (alpha * beta * beta * s, alpha * alpha * beta * beta * q3))
    anti = ((h * snc, q3), (c, q2), (-alpha * s, q1), (-beta * beta * c, wa + wb * c * inv_e))
    if family == "both":
        return sym, anti
    return sym if family == 0 else anti


def _end_rows(values, k_u, k_theta, weights=None):
    """The two boundary rows at x = 1 (force and moment balance) from the end values."""
    u, du, ddu, shear = values
    (au, bu), (at, bt) = weights or (_row_weights(k_u), _row_weights(k_theta))
    r1 = (au * shear[0] - bu * u[0], au * shear[1] - bu * u[1])
    r2 = (at * ddu[0] + bt * du[0], at * ddu[1] + bt * du[1])
    return r1, r2


def _end_matrix(alpha, beta, k_u, k_theta, family, weights=None):
    """2x2 boundary matrix at x = 1 (xi = 1/2), entries broadcast over alpha.

    Rows: corrected Eq. (10), -phi''' + p phi' = -k_u phi, written as
    (phi''' - p phi') - k_u phi = 0; and Eq. (11), phi'' + k_theta phi' = 0
    (docs/assumptions.md#eqs-8-11: the damper terms enter as k -> k + d lambda).
    """
    weights = weights or (_row_weights(k_u), _row_weights(k_theta))
    if family == "both":
        sym, anti = _end_values(alpha, beta, "both")
        return _end_rows(sym, k_u, k_theta, weights), _end_rows(anti, k_u, k_theta, weights)
    return _end_rows(_end_values(alpha, beta, family), k_u, k_theta, weights)


def _det(r1, r2):
    """Determinant and the magnitude of its two products (to judge cancellation noise)."""
    a, b = r1[0] * r2[1], r1[1] * r2[0]
    return a - b, np.abs(a) + np.abs(b)


def _beta(alpha, p):
    """beta = sqrt(alpha^2 + p), Eq. (14)."""
    return np.sqrt(alpha * alpha + p)  # Eq. (14): beta^2 = alpha^2 + p


def frequency_equation(alpha, p, k_u, k_theta):
    """The frequency equation g(alpha, p, k_theta, k_u) of Eq. (15), split by symmetry.

    Parameters
    ----------
    alpha : float or array_like
        Root variable alpha of Eq. (14), dimensionless, >= 0.
    p : float
        Nondimensional tension p = N l^2 / EI (Eq. 6), >= 0.
    k_u, k_theta : float
        Nondimensional transverse and rotational end stiffness (Eq. 6), in [0, inf].

    Returns
    -------
    (g_symmetric, g_antisymmetric) : tuple of ndarray
        The determinants of the symmetric and antisymmetric families (dimensionless, each
        boundary row scaled by 1/(1 + k)); the natural frequencies are the positive roots
        of either.
    """
    alpha = np.asarray(alpha, dtype=float)
    beta = _beta(alpha, p)
    out = []
    for family in (0, 1):
        out.append(_det(*_end_matrix(alpha, beta, k_u, k_theta, family))[0])
    return out[0], out[1]


def omega_from_alpha(alpha, p):
    """Nondimensional natural frequency w = alpha^2 sqrt(1 + p/alpha^2), Eq. (16).

    Parameters
    ----------
    alpha : float or array_like
        Root variable alpha of Eq. (14), dimensionless, >= 0.
    p : float or array_like
        Nondimensional tension p = N l^2 / EI (Eq. 6), >= 0.

    Returns
    -------
    numpy.ndarray
        w = alpha beta (nondimensional; the frequency in Hz is w0 w / 2 pi, Eq. 6).
    """
    alpha = np.asarray(alpha, dtype=float)
    return alpha * _beta(alpha, p)  # = alpha * beta, docs/assumptions.md#eq-14-16


def alpha_from_omega(omega, p):
    """Invert Eq. (16): alpha^2 = sqrt(p^2/4 + w^2) - p/2, in a cancellation-free form.

    Parameters
    ----------
    omega : float or array_like
        Nondimensional natural frequency w (Eq. 16), >= 0.
    p : float or array_like
        Nondimensional tension p = N l^2 / EI (Eq. 6), >= 0.

    Returns
    -------
    numpy.ndarray
        alpha of Eq. (14), dimensionless, >= 0.
    """
    omega = np.asarray(omega, dtype=float)
    return np.sqrt(2 * omega**2 / (p + np.sqrt(p * p + 4 * omega**2)))


# ---------------------------------------------------------------------------
# Root finding
# ---------------------------------------------------------------------------
def _bracketed_roots(fun, a, b, fa, fb, xtol=1e-13, maxiter=60):
    """Vectorised safeguarded secant on brackets [a, b] with fa*fb < 0.

    Each iteration takes the secant step through the two latest iterates (order ~1.6; not
    Illinois: no function value is down-weighted), replaced by the bracket's midpoint when
    the step is not finite or would leave the current bracket, and then shrinks the
    bracket to the side whose sign differs from ``fx``. A root stops (is frozen) once its
    step is below ``xtol * (1 + |x|)`` or its residual is rounding noise,
    ``|fx| <= 4e-16 * mag`` (``fun`` returns the value and the magnitude of the terms it
    cancelled); all stop after at most ``maxiter`` iterations. Returns the latest iterate.
    """
    lo, hi, flo = (np.array(v, dtype=float) for v in (a, b, fa))
    x0, f0, x1, f1 = lo.copy(), flo.copy(), hi.copy(), np.array(fb, dtype=float)
    active = np.ones(lo.shape, dtype=bool)
    for _ in range(maxiter):
        x = x1 - f1 * (x1 - x0) / np.where(f1 == f0, np.nan, f1 - f0)
        bad = ~np.isfinite(x) | (x <= lo) | (x >= hi)
        x = np.where(bad, 0.5 * (lo + hi), x)
        fx, mag = fun(x)
        left = np.sign(fx) == np.sign(flo)
        step = np.abs(x - x1)
        lo = np.where(active & left, x, lo)
        flo = np.where(active & left, fx, flo)
        hi = np.where(active & ~left, x, hi)
        x0 = np.where(active, x1, x0)
        f0 = np.where(active, f1, f0)
        x1 = np.where(active, x, x1)
        f1 = np.where(active, fx, f1)
        active &= (step > xtol * (1 + np.abs(x))) & (np.abs(fx) > 4e-16 * mag)
        if not active.any():
            break
    return x1


def _scan_grid(alpha_lo: float, alpha_hi: float) -> np.ndarray:
    """Root-scan grid: geometric from ``alpha_lo`` to 1, then steps of ``_GRID_STEP``."""
    n_lo = max(2, int(math.ceil(math.log(1.0 / alpha_lo) / 0.15)) + 1)
    lo = np.geomspace(alpha_lo, 1.0, n_lo)
    hi = np.arange(1.0, alpha_hi + _GRID_STEP, _GRID_STEP)
    return np.concatenate([lo[:-1], hi])


_NOISE = 1e-12  # |det| below this fraction of its terms is rounding noise, not a sign
_RIGID_OMEGA2 = 1e-16  # below this w^2 a rigid-like mode is taken from its Rayleigh quotient
_ALPHA_FLOOR = 1e-3  # scan start when no rigid-like root needs resolving


def _rigid_like(p, k_u, k_theta):
    """Rayleigh estimates w^2 of the spring-supported translation and rotation modes.

    phi = 1 gives w^2 = 2 k_u; phi = sqrt(12) (x - 1/2) gives w^2 = 12 p + 6 k_u + 24 k_theta
    (Eq. 18 with the rigid shapes). These are upper bounds of the lowest root of each family,
    exact to relative O(w^2 / w_elastic^2).
    """
    ku = np.minimum(k_u, 1e300)
    kt = np.minimum(k_theta, 1e300)
    return 2.0 * ku, 12.0 * p + 6.0 * ku + 24.0 * kt


def _sign_changes(g, mag, below):
    """(row, i, j) of sign changes of g along axis 1, skipping noise and masked points."""
    n, m = g.shape
    sign = np.where((np.abs(g) <= _NOISE * mag) | below, 0.0, np.sign(g))
    idx = np.where(sign != 0, np.arange(m)[None, :], 0)
    last = np.maximum.accumulate(idx, axis=1)  # last index with a sign, up to j
    prev = np.concatenate([np.zeros((n, 1), dtype=int), last[:, :-1]], axis=1)
    prev_sign = np.take_along_axis(sign, prev, axis=1)
    change = (sign != 0) & (prev_sign * sign < 0)
    change[:, 0] = False
    rows, j = np.nonzero(change)
    return rows, prev[rows, j], j


def _all_roots(p, k_u, k_theta, alpha_hi):
    """Every root of both symmetry families below ``alpha_hi``, for many parameter rows.

    ``p``, ``k_u``, ``k_theta`` are 1-D arrays (one row each). Returns flat arrays
    ``(row, alpha, family, rigid)``.
    """
    w2 = _rigid_like(p, k_u, k_theta)
    rigid_rows, lo_rows = [], []
    for fam in (0, 1):
        rig = (w2[fam] > 0) & (w2[fam] < _RIGID_OMEGA2)
        with np.errstate(divide="ignore", invalid="ignore"):
            a_est = alpha_from_omega(np.sqrt(np.where(w2[fam] > 0, w2[fam], 1.0)), p)
        lo_rows.append(np.where((w2[fam] > 0) & ~rig,
                                np.clip(1e-2 * a_est, 1e-150, _ALPHA_FLOOR), _ALPHA_FLOOR))
        rigid_rows.append(rig)
    grid = _scan_grid(float(min(lo_rows[0].min(), lo_rows[1].min())), alpha_hi)
    P, G = p[:, None], grid[None, :]
    both = _end_matrix(G, _beta(G, P), k_u[:, None], k_theta[:, None], "both",
                       (_row_weights(k_u[:, None]), _row_weights(k_theta[:, None])))
    rows, a_lo, a_hi, g_lo, g_hi, fams = [], [], [], [], [], []
    for fam in (0, 1):
        g, mag = _det(*both[fam])
        r, i, j = _sign_changes(g, mag, G < lo_rows[fam][:, None])
        rows.append(r)
        a_lo.append(grid[i])
        a_hi.append(grid[j])
        g_lo.append(g[r, i])
        g_hi.append(g[r, j])
        fams.append(np.full(r.size, fam))
    rows, a_lo, a_hi, g_lo, g_hi, fams = (np.concatenate(v) for v in
                                           (rows, a_lo, a_hi, g_lo, g_hi, fams))
    alpha = np.empty(0)
    if rows.size:
        pr, kur, ktr, sym = p[rows], k_u[rows], k_theta[rows], fams == 0
        wts = (_row_weights(kur), _row_weights(ktr))

        def fun(a):
            """Each bracket's own family determinant and its term magnitude at ``a``."""
            m0, m1 = _end_matrix(a, _beta(a, pr), kur, ktr, "both", wts)
            (g0, mag0), (g1, mag1) = _det(*m0), _det(*m1)
            return np.where(sym, g0, g1), np.where(sym, mag0, mag1)

        alpha = _bracketed_roots(fun, a_lo, a_hi, g_lo, g_hi)
    out_rows, out_alpha, out_fam, out_rigid = [rows], [alpha], [fams], [np.zeros(rows.size,
                                                                                bool)]
    for fam in (0, 1):
        rr = np.nonzero(rigid_rows[fam])[0]
        out_rows.append(rr)
        out_alpha.append(alpha_from_omega(np.sqrt(w2[fam][rr]), p[rr]))
        out_fam.append(np.full(rr.size, fam))
        out_rigid.append(np.ones(rr.size, bool))
    return tuple(np.concatenate(v) for v in (out_rows, out_alpha, out_fam, out_rigid))


def _find_roots(p, k_u, k_theta, n_modes):
    """The lowest ``n_modes`` roots of each parameter row: (alpha, family, rigid), (n, n_modes)."""
    n = p.size
    alpha = np.full((n, n_modes), np.nan)
    family = np.zeros((n, n_modes), dtype=int)
    rigid = np.zeros((n, n_modes), dtype=bool)
    todo = np.arange(n)
    alpha_hi = (n_modes + 1.0) * math.pi
    for _ in range(60):
        r, a, f, rg = _all_roots(p[todo], k_u[todo], k_theta[todo], alpha_hi)
        order = np.lexsort((a, r))
        r, a, f, rg = r[order], a[order], f[order], rg[order]
        counts = np.bincount(r, minlength=todo.size)
        start = np.concatenate([[0], np.cumsum(counts)[:-1]])
        rank = np.arange(r.size) - start[r]
        keep = rank < n_modes
        out_rows = todo[r[keep]]
        alpha[out_rows, rank[keep]] = a[keep]
        family[out_rows, rank[keep]] = f[keep]
        rigid[out_rows, rank[keep]] = rg[keep]
        todo = todo[counts < n_modes]
        if todo.size == 0:
            return alpha, family, rigid
        alpha_hi += 2 * math.pi
    raise ModelError(f"could not find {n_modes} roots of the frequency equation "
                     f"(p={p[todo[0]]}, k_u={k_u[todo[0]]}, k_theta={k_theta[todo[0]]})")


# ---------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class BeamModes:
    """Undamped modes of the pre-stressed beam with the damping of Eq. (19).

    All quantities are nondimensional (Eq. 6); arrays have length ``n_modes`` in
    ascending frequency.

    Attributes
    ----------
    p, k_u, k_theta, d_u, d_theta, d_e, d_i : float
        The arguments of :func:`solve_modes` (nondimensional, Eq. 6).
    alpha, beta : ndarray
        Roots of Eq. (15) and beta = sqrt(alpha^2 + p) (Eq. 14).
    omega : ndarray
        Natural frequencies from Eq. (16), w = alpha beta.
    omega_rayleigh : ndarray
        The same from the Rayleigh quotient of the mode shape, Eq. (18).
    zeta : ndarray
        Damping ratios from Eq. (19).
    boundary_u, boundary_theta : ndarray
        (phi(0)^2 + phi(1)^2)/int phi^2 and (phi'(0)^2 + phi'(1)^2)/int phi^2, so that
        Eq. (19) reads zeta = d_e/(2w) + w d_i/2 + (d_u b_u + d_theta b_theta)/(2w).
    strain_fraction : ndarray
        Share of the beam's bending-plus-tension energy, int(phi''^2 + p phi'^2), in
        w^2 int phi^2 (the rest is stored in the end springs).
    symmetric : ndarray of bool
        Whether each mode is symmetric about midspan.
    coefficients : ndarray, shape (n_modes, 2)
        Weights of the two basis functions of the mode's symmetry family (normalised).
    rigid_like : ndarray of bool
        Modes below double-precision resolution, taken from their rigid shape.
    """

    p: float
    k_u: float
    k_theta: float
    d_u: float
    d_theta: float
    d_e: float
    d_i: float
    alpha: np.ndarray
    beta: np.ndarray
    omega: np.ndarray
    omega_rayleigh: np.ndarray
    zeta: np.ndarray
    boundary_u: np.ndarray
    boundary_theta: np.ndarray
    strain_fraction: np.ndarray
    symmetric: np.ndarray
    coefficients: np.ndarray = field(repr=False)
    rigid_like: np.ndarray = field(repr=False, default=None)

    @property
    def n_modes(self) -> int:
        """Number of modes held."""
        return int(self.alpha.size)

    def shape(self, x, mode: int = 1, derivative: int = 0) -> np.ndarray:
        """Mode shape phi(x) of Eq. (13), normalised to int_0^1 phi^2 dx = 1.

        Parameters
        ----------
        x : array_like
            Nondimensional axial coordinate in [0, 1].
        mode : int
            Mode number, 1-based.
        derivative : int
            0, 1 or 2 for phi, phi', phi'' (derivatives with respect to x).

        Returns
        -------
        numpy.ndarray
            The shape (dimensionless, mass-normalised) at ``x``.

        Raises
        ------
        ModelError
            If ``mode`` or ``derivative`` is out of range.
        """
        if not 1 <= mode <= self.n_modes:
            raise ModelError(f"mode must be in 1..{self.n_modes}, got {mode}")
        if derivative not in (0, 1, 2):
            raise ModelError(f"derivative must be 0, 1 or 2, got {derivative}")
        i = mode - 1
        xi = np.asarray(x, dtype=float) - _H
        fam = 0 if self.symmetric[i] else 1
        a = 0.0 if self.rigid_like is not None and self.rigid_like[i] else self.alpha[i]
        vals = _basis(a, self.beta[i], xi, fam)[derivative]
        c = self.coefficients[i]
        return c[0] * vals[0] + c[1] * vals[1]

    def to_pandas(self):
        """One row per mode: the nondimensional ``alpha``, ``beta``, ``omega``, ``zeta``, ...

        Returns
        -------
        pandas.DataFrame
        """
        import pandas as pd

        return pd.DataFrame({
            "mode": np.arange(1, self.n_modes + 1), "alpha": self.alpha, "beta": self.beta,
            "omega": self.omega, "omega_rayleigh": self.omega_rayleigh, "zeta": self.zeta,
            "symmetric": self.symmetric, "strain_fraction": self.strain_fraction,
        })


def _validate(p, k_u, k_theta, d_u, d_theta, d_e, d_i, n_modes):
    """Checked scalar arguments of :func:`solve_modes`; raises :class:`ModelError`."""
    err = ModelError
    p = as_nonnegative(p, "p", error=err)
    k_u = as_nonnegative(k_u, "k_u", allow_inf=True, error=err)
    k_theta = as_nonnegative(k_theta, "k_theta", allow_inf=True, error=err)
    d_u = as_nonnegative(d_u, "d_u", allow_inf=True, error=err)
    d_theta = as_nonnegative(d_theta, "d_theta", allow_inf=True, error=err)
    d_e = as_nonnegative(d_e, "d_e", error=err)
    d_i = as_nonnegative(d_i, "d_i", error=err)
    n_modes = as_positive_int(n_modes, "n_modes", error=err)
    return p, k_u, k_theta, d_u, d_theta, d_e, d_i, n_modes


def _energy_term(k, value_sq):
    """k * value^2 with the convention inf * 0 = 0 (a rigid support does no work)."""
    k = np.asarray(k, dtype=float)
    return np.where(np.isinf(k), 0.0, k) * value_sq


def damping_ratio_eq19(omega, boundary_u, boundary_theta, d_u, d_theta, d_e, d_i):
    """Modal damping ratio of Eq. (19), the one implementation the package uses.

    zeta = d_e / (2 w) + w d_i / 2 + (d_u b_u + d_theta b_theta) / (2 w), everything
    nondimensional (Eq. 6); an infinite damper at a rigid end (b = 0) does no work. The
    w d_i / 2 term is kept as the paper writes it (docs/assumptions.md#eq-19).

    Parameters
    ----------
    omega : array_like
        Nondimensional natural frequency w of the mode (Eq. 16), > 0.
    boundary_u, boundary_theta : array_like
        Boundary integrals b_u = phi(0)^2 + phi(1)^2 and b_theta = phi'(0)^2 + phi'(1)^2 of
        the mass-normalised mode shape (dimensionless).
    d_u, d_theta : array_like
        Nondimensional transverse and rotational end dampers (Eq. 6).
    d_e, d_i : array_like
        Nondimensional external (viscous) and internal (Kelvin-Voigt) damping; d_i is the
        d_b of Eq. (6) (docs/assumptions.md#eq-6).

    Returns
    -------
    numpy.ndarray
        Damping ratio zeta (dimensionless), broadcast over the arguments.
    """
    omega = np.asarray(omega, dtype=float)
    boundary = _energy_term(d_u, boundary_u) + _energy_term(d_theta, boundary_theta)
    return d_e / (2 * omega) + omega * d_i / 2 + boundary / (2 * omega)  # Eq. (19)


def _solve_rows(p, k_u, k_theta, d_u, d_theta, d_e, d_i, n_modes):
    """Undamped modes and Eq. (19) damping for many parameter rows (1-D arrays, length n).

    Returns a dict of arrays of shape (n, n_modes) (coefficients: (n, n_modes, 2)).
    """
    alpha, family, rigid = _find_roots(p, k_u, k_theta, n_modes)
    P = np.broadcast_to(p[:, None], alpha.shape)
    beta = _beta(alpha, P)
    omega = omega_from_alpha(alpha, P)  # Eq. (16)
    coeffs = np.empty(alpha.shape + (2,))
    phi_end = np.empty(alpha.shape)
    dphi_end = np.empty(alpha.shape)
    int_strain = np.empty(alpha.shape)
    xi_q = _QX - _H
    KU = np.broadcast_to(k_u[:, None], alpha.shape)
    KT = np.broadcast_to(k_theta[:, None], alpha.shape)
    for fam in (0, 1):
        sel = family == fam
        if not sel.any():
            continue
        # A rigid-like root below double precision has the exact rigid shape (alpha = 0).
        a = np.where(rigid[sel], 0.0, alpha[sel])
        b, ps = beta[sel], P[sel]
        ends = _end_values(a, b, fam)
        r1, r2 = _end_rows(ends, KU[sel], KT[sel])
        # Null vector of [[r1_0, r1_1], [r2_0, r2_1]] from the better-conditioned row;
        # the rigid shape is the first basis function.
        use_r1 = np.hypot(r1[0], r1[1]) >= np.hypot(r2[0], r2[1])
        c1 = np.where(rigid[sel], 1.0, np.where(use_r1, r1[1], r2[1]))
        c2 = np.where(rigid[sel], 0.0, np.where(use_r1, -r1[0], -r2[0]))
        u, du, ddu, _ = _basis(a[:, None], b[:, None], xi_q[None, :], fam)
        phi = c1[:, None] * u[0] + c2[:, None] * u[1]
        dphi = c1[:, None] * du[0] + c2[:, None] * du[1]
        ddphi = c1[:, None] * ddu[0] + c2[:, None] * ddu[1]
        scale = 1.0 / np.sqrt(phi**2 @ _QW)  # normalise: int_0^1 phi^2 dx = 1
        # Sign convention: the largest excursion of phi is positive.
        imax = np.argmax(np.abs(phi), axis=1)
        scale *= np.sign(phi[np.arange(a.size), imax])
        coeffs[sel] = np.stack([c1 * scale, c2 * scale], axis=-1)
        ue, due, _, _ = ends
        phi_end[sel] = (c1 * ue[0] + c2 * ue[1]) * scale
        dphi_end[sel] = (c1 * due[0] + c2 * due[1]) * scale
        int_strain[sel] = (ddphi**2 + ps[:, None] * dphi**2) @ _QW * scale**2

    # Ends: |phi(0)| = |phi(1)| and |phi'(0)| = |phi'(1)| by symmetry; int phi^2 = 1.
    b_u = 2 * phi_end**2
    b_t = 2 * dphi_end**2
    omega2_r = int_strain + _energy_term(KU, b_u) + _energy_term(KT, b_t)  # Eq. (18)
    DU = np.broadcast_to(np.asarray(d_u, dtype=float)[..., None], alpha.shape)
    DT = np.broadcast_to(np.asarray(d_theta, dtype=float)[..., None], alpha.shape)
    zeta = damping_ratio_eq19(omega, b_u, b_t, DU, DT, d_e, d_i)
    return dict(alpha=alpha, beta=beta, omega=omega, omega_rayleigh=np.sqrt(omega2_r),
                zeta=zeta, boundary_u=b_u, boundary_theta=b_t,
                strain_fraction=int_strain / omega2_r, symmetric=family == 0,
                coefficients=coeffs, rigid_like=rigid)


def solve_modes(p, k_u, k_theta, d_u=0.0, d_theta=0.0, d_e=0.0, d_i=0.0, n_modes=3
                ) -> BeamModes:
    """Lowest ``n_modes`` modes of the tensioned beam with end springs (Eqs. 13-19).

    Parameters
    ----------
    p : float
        Nondimensional tensile axial force p = N l^2 / EI (Eq. 6), >= 0.
    k_u, k_theta : float
        Nondimensional transverse and rotational end stiffness (Eq. 6), in [0, inf];
        0 is a free end, ``numpy.inf`` a rigid one.
    d_u, d_theta : float
        Nondimensional transverse and rotational end damping (Eq. 6), >= 0.
    d_e, d_i : float
        Nondimensional external and internal (material) damping (Eq. 6), >= 0.
    n_modes : int
        Number of modes, >= 1.

    Returns
    -------
    BeamModes
        ``.alpha`` (roots of Eq. 15), ``.omega`` (Eq. 16), ``.zeta`` (Eq. 19), and more.

    Raises
    ------
    ModelError
        If an argument is negative, NaN or not a number (``p``, ``d_e``, ``d_i`` must also
        be finite), or ``n_modes`` is not a positive integer.

    Notes
    -----
    Spring-supported rigid-like modes are modes and are returned in order; exact
    zero-frequency rigid-body modes (which need k_u = 0) are not
    (docs/assumptions.md#lowest-mode).
    """
    p, k_u, k_theta, d_u, d_theta, d_e, d_i, n_modes = _validate(
        p, k_u, k_theta, d_u, d_theta, d_e, d_i, n_modes)
    rows = _solve_rows(np.array([p]), np.array([k_u]), np.array([k_theta]), np.array([d_u]),
                       np.array([d_theta]), d_e, d_i, n_modes)
    return BeamModes(p=p, k_u=k_u, k_theta=k_theta, d_u=d_u, d_theta=d_theta, d_e=d_e,
                     d_i=d_i, **{k: v[0] for k, v in rows.items()})


def solve_modes_many(p, k_u, k_theta, d_u=0.0, d_theta=0.0, d_e=0.0, d_i=0.0, n_modes=3
                     ) -> dict[str, np.ndarray]:
    """:func:`solve_modes` for many parameter sets at once (vectorised; much faster per set).

    Parameters
    ----------
    p, k_u, k_theta, d_u, d_theta : array_like
        As for :func:`solve_modes`, broadcast to a common 1-D shape (n,).
    d_e, d_i : float
        As for :func:`solve_modes`.
    n_modes : int
        Number of modes.

    Returns
    -------
    dict of ndarray
        The fields of :class:`BeamModes` (``alpha``, ``omega``, ``zeta``, ...), each of
        shape (n, n_modes).

    Raises
    ------
    ModelError
        If an argument is not numeric, negative or NaN, ``p`` is infinite, the arrays do
        not broadcast, or ``n_modes`` is not a positive integer.
    """
    names = ("p", "k_u", "k_theta", "d_u", "d_theta")
    values = (p, k_u, k_theta, d_u, d_theta)
    arrs = []
    for name, value in zip(names, values, strict=True):
        try:
            arrs.append(np.atleast_1d(np.asarray(value, dtype=float)))
        except (TypeError, ValueError):
            raise ModelError(f"{name} must be numeric, got {value!r}") from None
    try:
        arrs = np.broadcast_arrays(*arrs)
    except ValueError:
        shapes = ", ".join(f"{n} {a.shape}" for n, a in zip(names, arrs, strict=True))
        raise ModelError(f"arguments do not broadcast to one shape: {shapes}") from None
    for name, arr in zip(names, arrs, strict=True):
        if np.isnan(arr).any() or (arr < 0).any():
            raise ModelError(f"{name} must be >= 0 and not NaN")
    if not np.isfinite(arrs[0]).all():
        raise ModelError("p must be finite")
    d_e = as_nonnegative(d_e, "d_e", error=ModelError)
    d_i = as_nonnegative(d_i, "d_i", error=ModelError)
    n_modes = as_positive_int(n_modes, "n_modes", error=ModelError)
    flat = [a.ravel() for a in arrs]
    return _solve_rows(*flat, d_e, d_i, n_modes)


# ---------------------------------------------------------------------------
# Beyond the paper: the exact damped boundary-value problem
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class DampedModes:
    """Complex eigenvalues of the damped problem, Eqs. (7)-(11) corrected.

    Attributes
    ----------
    lam : ndarray of complex
        Eigenvalues lambda = -zeta w + i w sqrt(1 - zeta^2) (Eq. 12), nondimensional.
    omega : ndarray
        |lambda|, the undamped-equivalent natural frequency (nondimensional).
    zeta : ndarray
        -Re(lambda)/|lambda|, the exact damping ratio (dimensionless).
    zeta_eq19 : ndarray
        The approximation of Eq. (19) for comparison (dimensionless).
    undamped : BeamModes
        The undamped modes the iterations started from.
    """

    lam: np.ndarray
    omega: np.ndarray
    zeta: np.ndarray
    zeta_eq19: np.ndarray
    undamped: BeamModes = field(repr=False)


def _damped_det(lam, p, k_u, k_theta, d_u, d_theta, d_e, d_i, family):
    """Boundary determinant of one symmetry family of the damped problem at complex lam."""
    # Eq. (7), with the prime where docs/assumptions.md#eq-7 puts it:
    # (1 + d_i lam)(phi'''' - p phi'') + (lam^2 + d_e lam) phi = 0, so
    # phi'''' - p phi'' - W^2 phi = 0 with W^2 = -(lam^2 + d_e lam)/(1 + d_i lam).
    w2 = -(lam * lam + d_e * lam) / (1 + d_i * lam)
    root = np.sqrt(p * p / 4 + w2)
    alpha = np.sqrt(root - p / 2)
    beta = np.sqrt(root + p / 2)
    u, du, ddu, shear = _end_values(np.complex128(alpha), np.complex128(beta), family)
    rows = []
    # Corrected Eqs. (10)-(11) with k -> k + d lambda (docs/assumptions.md#eqs-8-11):
    # shear - k_eff phi = 0 and
    # phi'' + k_eff phi' = 0; a rigid support (k or d infinite) is phi(1) = 0 or phi'(1) = 0.
    for k, d, force, value, sign in ((k_u, d_u, shear, u, -1.0),
                                     (k_theta, d_theta, ddu, du, 1.0)):
        if np.isinf(k) or np.isinf(d):
            rows.append(value)
        else:
            keff = k + d * lam
            rows.append(tuple((f + sign * keff * v) / (1.0 + k)
                              for f, v in zip(force, value, strict=True)))
    return _det(*rows)[0]


def solve_damped_modes(p, k_u, k_theta, d_u=0.0, d_theta=0.0, d_e=0.0, d_i=0.0, n_modes=3
                       ) -> DampedModes:
    """Solve the damped boundary-value problem exactly for complex lambda.

    Goes beyond the paper, which calls this hard: the damper terms ``d lambda`` of the
    corrected Eqs. (8)-(11) and the internal/external damping of Eq. (7) are kept, and each
    root is found by a complex secant iteration started from the undamped mode and the
    damping ratio of Eq. (19).

    Parameters
    ----------
    p, k_u, k_theta, d_u, d_theta, d_e, d_i : float
        As for :func:`solve_modes` (nondimensional, Eq. 6).
    n_modes : int
        Number of modes, >= 1.

    Returns
    -------
    DampedModes
        Complex eigenvalues ``.lam`` (nondimensional), exact ``.zeta`` and Eq. (19)'s
        ``.zeta_eq19`` per mode.

    Raises
    ------
    ModelError
        On an invalid argument (as :func:`solve_modes`), or when the secant iteration does
        not converge (damping so heavy that the undamped start is too far from the root).
    """
    from scipy.optimize import newton

    und = solve_modes(p, k_u, k_theta, d_u, d_theta, d_e, d_i, n_modes)
    lam = np.empty(und.n_modes, dtype=complex)
    for i in range(und.n_modes):
        w, z = und.omega[i], min(und.zeta[i], 0.5)
        guess = complex(-z * w, w * math.sqrt(1 - z * z))  # Eq. (12)
        fam = 0 if und.symmetric[i] else 1

        def fun(lmb, fam=fam):
            """The damped determinant of this mode's family at complex ``lmb``."""
            return complex(_damped_det(lmb, und.p, und.k_u, und.k_theta, und.d_u,
                                       und.d_theta, und.d_e, und.d_i, fam))

        try:
            lam[i] = newton(fun, guess, x1=guess * (1 + 1e-6) + 1e-9j,
                            tol=1e-13 * abs(guess), maxiter=200)
        except (RuntimeError, ZeroDivisionError, OverflowError) as exc:
            raise ModelError(f"damped mode {i + 1} did not converge (p={und.p}, "
                             f"k_u={und.k_u}, k_theta={und.k_theta}, d_u={und.d_u}, "
                             f"d_theta={und.d_theta}): {exc}") from None
    omega = np.abs(lam)
    return DampedModes(lam=lam, omega=omega, zeta=-lam.real / omega, zeta_eq19=und.zeta,
                       undamped=und)
