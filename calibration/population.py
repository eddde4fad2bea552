"""A bolt type as a population: hierarchical calibration of the type and its bolt-to-bolt spread.

Model (docs/assumptions.md#population-model)
--------------------------------------------
Observables of one row (a tap of bolt b at known tension N): ``y = (ln f_1, .., ln f_K,
ln zeta_1)``, f in Hz, with NaN for a mode that was not identified. For bolt b::

    y = g(N; theta) + Z(N) delta_b + eps,    delta_b ~ N(0, Sigma),   eps ~ N(0, diag(s^2))

- ``g(N; theta)``: the forward model (Eqs. 6, 16, 19-23) at the type's mean log-parameters
  theta (the free coefficients of :mod:`calibration.fit`, c1..c4 and damping);
- ``delta_b``: the bolt's random effect, constant over its whole tightening sequence, with
  ``Sigma`` over the components (``RANDOM_EFFECTS``) diagonal except for the correlation of
  ``ln_w0_scale`` and ``ln_tension_scale`` (``CORRELATED_GEOMETRY``: E, l and d move both,
  with opposite signs):

  - ``ln_w0_scale``: a common log-frequency offset, the bolt's own ``w0 = sqrt(EI/(rho A l^4))``
    (Eq. 6): E, rho, d and l all enter it; column of Z: 1 for every ln f, 0 for ln zeta;
  - ``mode_k`` (only with two or more modes): a per-mode offset of ln f_k;
  - ``ln_tension_scale``: the bolt's own ``p = N l^2/EI`` per newton (Eq. 6), i.e. a shift
    along the tension axis; column of Z: d g / d ln N (mode- and tension-dependent: the lower
    modes feel tension more);
  - ``ln_kn_scale``: the bolt's boundary stiffness ``k_n`` (Eq. 20) scaled by a factor;
    column: d g / d ln c1 (matters most at low tension and for the higher modes);
  - ``ln_kn_onset``: how early the bolt's ends stiffen with tension, a change of ln c2 in
    Eq. (20) (k_n ~ c1 c2 p at low p, c1 at high p): the shape of the boundary law;
  - ``ln_kn_softening``, ``ln_kn_recovery``: the other two coefficients of Eq. (20), ln c3
    (depth of the low-tension softening ``1 / (1 + c3 exp(-c4 p))``) and ln c4 (how fast it
    fades with tension); columns d g / d ln c3, d g / d ln c4;
  - ``ln_damping_scale``: a per-bolt offset of ln zeta (friction, surface state);

  so the cross-mode covariance of a new bolt ``Z(N) Sigma Z(N)^T`` emerges from the physics;
- ``eps``: tap-to-tap repeatability ``s_j`` of each observable.

Fit, and why this way
---------------------
theta, Sigma and s are fitted by **marginal likelihood** over the bolts, delta_b integrated
out exactly after linearising g in delta. Every bolt contributes
``N(y_b; g(theta + d_b) - Z_b d_b, Z_b Sigma Z_b^T + diag(s^2))`` over its identified cells,
with ``d_b`` the bolt's conditional mode of its four boundary effects (ln c1..ln c4) and
``Z_b`` the design at ``theta + d_b`` (first-order conditional estimation, FOCE; the other
effects enter g linearly, exactly for ln_w0_scale, mode_k, ln_damping_scale). The fit
alternates: maximise over (theta, Sigma, s) with Z_b and d_b held, then Gauss-Newton steps of
each d_b (``E[delta_b | y_b]`` of the linearised model, iterated), in rounds until the nll
stops falling (up to 8; the best state is kept). Why not about theta alone (first order,
d_b = 0): bolts of one type differ in their boundary coefficients by tens of percent,
where g is curved in ln c (measured in docs/population.md; tests/test_population.py
``TestConditionalLinearisation``); first order then puts the
curvature into the tap stds and inflated boundary stds. A new bolt's spread is tabulated at
theta (``Z(N) Sigma Z(N)^T``) with the second-order term of the boundary effects: a Monte
Carlo of delta through the nonlinear model gained nothing beyond it in the validation worlds
(2-43 kN), but at 1 kN the linear term alone missed a direction (docs/population.md). With a
physical population's own parameters the second-order term still misses one direction where
the softening fades (5.6x at 2.5 kN for M12x260, 2.7x at 10 kN for M12x140;
``scripts/spread_propagation.py``, docs/population.md "Session 6"). The
start is the pooled linear least-squares fit of mode 1 (:func:`calibration.fit.calibrate`);
every free coefficient is then refitted with a weak normal prior (``PRIOR_LOG_STD`` in ln,
about that start) that keeps unseen directions from wandering.

Outliers and robustness: after a fit, each cell's conditional residual (the bolt's own
random effect, its BLUP, removed) is divided by the robust scale of its observable
(``MAD_TO_STD`` x MAD). Cells beyond ``OUTLIER_Z`` (5) are flagged by file, row and column and,
unless ``keep_outliers``, left out of the next fit. The ``loss`` (``soft_l1`` by default)
further down-weights large residuals (iteratively reweighted: a cell's variance is divided by
the loss's weight rho'(z) at z = (r / (3 s))^2). Up to ``MAX_PASSES`` fits, until the
flags stop changing.

Prediction for a NEW bolt, tabulated on a tension grid (the config's ``population``):
``between_bolt_cov(N) = Z(N) Sigma Z(N)^T`` with Sigma the posterior mean ``E[Sigma | bolts]``
(:mod:`calibration.spread_posterior`; :func:`_spread_posterior`), not the most likely Sigma:
from a few bolts that one is biased low, and stds of effects the bolts share collapse to
zero. Z and Sigma also hold the second-order
term of the boundary effects as pseudo-effects (:func:`_second_order`: at low tension the
spread leaves the linear span); ``mean_cov(N) = J(N) C J(N)^T`` with J the
Jacobian of the observables in the log-coefficients and C the covariance of theta (inverse
Fisher information of the marginal likelihood plus the weak prior ``PRIOR_LOG_STD``), so
a direction the data do not see keeps its prior spread; ``tap_std = s``.
The factors themselves are stored too (``random_effects_design`` Z(N), ``random_effects_cov``
Sigma, ``mean_design`` J(N), ``mean_parameter_cov`` C): a bolt's offsets at two tensions are
correlated as ``Z(N1) Sigma Z(N2)^T + J(N1) C J(N2)^T``, which the tracker's persistent state
needs and the per-tension covariances cannot give.

One bolt only: Sigma cannot be estimated. It is set to ``DEFAULT_SIGMA`` from tolerances
(documented beside it), the report says so, and the section carries
``default_between_bolt: true``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import cho_factor, cho_solve
from scipy.optimize import minimize

from estimator.constants import LOSS_NAMES, MAD_TO_STD, N_PER_KN
from estimator.exceptions import CalibrationError
from estimator.model.bolt import BoltModel, normal_stiffness
from estimator.model.config import (
    BOUNDARY_EFFECT_NAMES,
    MISFIT_CORRELATION_LENGTH,
    BoltConfig,
    Discrepancy,
    Population,
    population_observables,
)

from .data import TrainingData, damping_column, frequency_column
from .evaluator import ModalTable, modal_quantities
from .fit import ROBUST_F_SCALE, calibrate
from .spread_posterior import SpreadPosterior, sample_spread

__all__ = ["PopulationCalibration", "Outlier", "calibrate_population", "RANDOM_EFFECTS",
           "DEFAULT_SIGMA", "OUTLIER_Z", "GRID_POINTS", "boundary_effects"]

logger = logging.getLogger(__name__)

#: Random-effect components, in this order (see the module docstring).
RANDOM_EFFECTS = ("ln_w0_scale", "mode_k", "ln_tension_scale", "ln_kn_scale",
                  "ln_kn_onset", "ln_kn_softening", "ln_kn_recovery", "ln_damping_scale")
#: Random effects that are a bolt's own change of one coefficient of Eq. (20), in log units:
#: g is nonlinear in these, and the fit linearises each bolt about its own conditional mode.
COEFFICIENT_EFFECTS = {"ln_kn_scale": "c1", "ln_kn_onset": "c2", "ln_kn_softening": "c3",
                       "ln_kn_recovery": "c4"}
#: Linearise each bolt's random effect about its conditional mode (first-order conditional
#: estimation) instead of about zero (first order): True by default.
CONDITIONAL_LINEARISATION = True
#: Rounds of (fit, update of the conditional modes) per marginal-likelihood fit: they
#: continue, up to _MAX_ROUNDS, while one lowers the nll by more than _ROUND_TOL; and the
#: Gauss-Newton steps of the modes per round.
_MAX_ROUNDS, _ROUND_TOL, _MODE_STEPS = 8, 0.5, 3
#: A bolt's conditional mode of a coefficient effect is kept within +/- this (ln units; the
#: tables cover it).
_DELTA_MAX = 1.0
#: Cells beyond this many robust sigma are outliers.
OUTLIER_Z = 5.0
MAX_PASSES = 4
#: Points of the tabulated tension grid of the population section.
GRID_POINTS = 24
#: Fewest rows, and bolts, for a higher mode to join the population.
MIN_MODE_ROWS, MIN_MODE_BOLTS = 3, 2
_H = 1e-4  # finite-difference step in log units
_HESSIAN_H = 0.05  # step of the second differences (log units): the spread is ~0.1-0.5
_TENSION_H = 1e-3  # step in ln N of the direct-solve tension Jacobian
_TABLE_STEP = 0.2  # ln k_n grid step of the tables: ~2e-7 relative in f (h^4 from 1e-8 at 0.1)
#: Weak prior of every free ln coefficient: normal, this std, about the pooled least-squares
#: start. It keeps directions the data do not see from wandering and gives them their
#: predictive spread in mean_cov.
PRIOR_LOG_STD = 2.0
#: A coefficient whose posterior log std stays above this fraction of the prior's is "not
#: identified" (the data shrink its variance less than 4x).
_UNIDENTIFIED_FRACTION = 0.5
_SIGMA_BOUNDS = (1e-6, 2.0)  # random-effect stds, log units
#: Physical floor of the common-scale std (log units): no two bolts share E, rho, l and d to
#: better than 0.1 %. Why a floor: a std that reaches ~0 has a zero gradient in ln sigma and
#: never comes back; the common scale then went into independent per-mode offsets (which
#: add spurious mode-ratio spread) in a boundary-dominated world (docs/population.md). The
#: tension scale has none: with a floor and the correlation, a world without any tension-
#: scale spread got ln_w0_scale 0.0072 for bolts whose rms offset was 0.0040.
_SIGMA_FLOOR = {"ln_w0_scale": 1e-3}
#: Fit the correlation of ``ln_w0_scale`` and ``ln_tension_scale`` (True by default). E, d
#: and l each move both w0 = sqrt(EI/(rho A l^4)) and p = N l^2/EI (Eq. 6), with opposite
#: signs (w0 ~ sqrt(E/rho) d/l^2, p/N ~ l^2/(E d^4)): a bolt with a higher w0 feels tension
#: less. Independent effects miss it, and the mode ratios, which carry the tension when the
#: common scale cancels, then get the wrong spread (docs/population.md).
CORRELATED_GEOMETRY = True
_RHO_BOUND = 0.995  # |correlation| of the geometric pair stays below this
_TAP_BOUNDS = (1e-6, 3.0)

# Conservative between-bolt default for one bolt, from tolerances (relative stds):
_E_REL, _RHO_REL = 0.01, 0.01  # batch spread of E and rho, about 1 %
# (docs/assumptions.md#population-sources)
_L_REL = 0.01  # effective length: nut position and washer stack, +/-2.5 mm on 250 mm
_D_REL = 0.005  # shank diameter: h13-class tolerance on 12 mm
#: One-bolt default of each random-effect std (log units).
DEFAULT_SIGMA = {
    # w0 ~ sqrt(E/rho) d / l^2 (Eq. 6, I = pi d^4/64, A = pi d^2/4)
    "ln_w0_scale": math.sqrt((_E_REL / 2) ** 2 + (_RHO_REL / 2) ** 2 + _D_REL**2
                             + (2 * _L_REL) ** 2),
    # p per newton ~ l^2 / (E d^4) (Eq. 6)
    "ln_tension_scale": math.sqrt((2 * _L_REL) ** 2 + _E_REL**2 + (4 * _D_REL) ** 2),
    "ln_kn_scale": 0.5,  # boundary stiffness within a factor ~1.6 (seating, engagement)
    "ln_kn_onset": 0.3,  # the tension at which the ends stiffen, within ~30 %
    "ln_kn_softening": 0.3,  # depth of the low-tension softening (c3), within ~30 %
    "ln_kn_recovery": 0.3,  # how fast it fades with tension (c4), within ~30 %
    "ln_damping_scale": 0.3,  # friction and surface state: ~30 % in zeta
    "mode_k": 0.002,  # per-mode part beyond the common scale
}


@dataclass(frozen=True)
class Outlier:
    """A training cell beyond ``OUTLIER_Z`` robust sigma of the population fit.

    Attributes
    ----------
    file : str
        Training file (or ``<training data>``).
    row : int
        Line number in the file (1-based index for arrays).
    column : str
        CSV column, e.g. ``damping_ratio`` or ``frequency_2_hz``.
    robust_z : float
        Conditional residual (bolt effect removed) over the robust scale of its column.
    value : float
        The cell's value (Hz or dimensionless).
    excluded : bool
        Left out of the fit (False with ``keep_outliers``).
    """

    file: str
    row: int
    column: str
    robust_z: float
    value: float
    excluded: bool = True

    def __str__(self) -> str:
        """One line: file, row, column, value and robust z."""
        return (f"{self.file}: row {self.row}: column '{self.column}': {self.value:.6g} is "
                f"{self.robust_z:+.1f} robust sigma from the fit"
                + ("" if self.excluded else " (kept: --keep-outliers)"))

    def to_dict(self) -> dict:
        """Plain-data form.

        Returns
        -------
        dict
            ``file``, ``row``, ``column``, ``robust_z`` (robust sigma), ``value`` (Hz, or
            dimensionless for damping) and ``excluded``.
        """
        return dataclasses.asdict(self)


class _Observables:
    """ln f_k (Hz) and ln zeta_1 at fixed tensions, for many coefficient rows, by ModalTable."""

    def __init__(self, config: BoltConfig, tension_N, modes, k_range_box):
        self.config = config
        self.model = BoltModel(config)
        self.modes = list(modes)
        self.n_modes = max(self.modes)
        self.tension_N = np.asarray(tension_N, float)
        p = self.model.p(self.tension_N)
        self.n = p.size
        self.p, self.index = np.unique(p, return_inverse=True)
        self.fixed = config.parameters()
        self.freq_scale = self.model.section.omega0_rad_s / (2 * math.pi)  # f = w0 w/2pi
        lo, hi = k_range_box
        k_lo = normal_stiffness(self.p, lo["c1"], lo["c2"], hi["c3"], lo["c4"])  # Eq. (20)
        k_hi = normal_stiffness(self.p, hi["c1"], hi["c2"], lo["c3"], hi["c4"])
        self.table = ModalTable(self.p, self.fixed["c_u"], self.fixed["c_theta"],
                                k_range=(k_lo, k_hi), n_modes=self.n_modes, step=_TABLE_STEP)

    def log_obs(self, rows: dict) -> np.ndarray:
        """Observables (m, n, d) for coefficient rows ``rows`` (each value shape (m,))."""
        params = {k: np.atleast_1d(np.asarray(rows.get(k, v), float))
                  for k, v in self.fixed.items()}
        omega, zeta = modal_quantities(params, self.p, self.table)
        omega, zeta = omega[:, self.index], zeta[:, self.index]
        with np.errstate(divide="ignore", invalid="ignore"):
            cols = [np.log(omega[..., k - 1] * self.freq_scale) for k in self.modes]
            cols.append(np.log(zeta[..., 0]))
        return np.stack(cols, axis=-1)

    def jacobian(self, values: dict, names) -> np.ndarray:
        """d observables / d ln(value) of each of ``names`` at ``values``: (n, d, len(names))."""
        k = len(names)
        rows = {n: np.full(2 * k, float(values.get(n, v))) for n, v in self.fixed.items()}
        for i, name in enumerate(names):
            rows[name][i] *= math.exp(_H)
            rows[name][k + i] *= math.exp(-_H)
        y = self.log_obs(rows)
        return np.moveaxis((y[:k] - y[k:]) / (2 * _H), 0, -1)

    def hessian(self, values: dict, names, h: float = _HESSIAN_H) -> np.ndarray:
        """d^2 observables / d ln(a) d ln(b) for ``names`` at ``values``: (n, d, k, k), by
        central differences of step ``h`` (log units)."""
        k = len(names)
        signs = [(a, b, sa, sb) for a in range(k) for b in range(a, k)
                 for sa, sb in ((1, 1), (1, -1), (-1, 1), (-1, -1))]
        rows = {n: np.full(len(signs) + 1, float(values.get(n, v)))
                for n, v in self.fixed.items()}
        for r, (a, b, sa, sb) in enumerate(signs):
            rows[names[a]][r] *= math.exp(sa * h)
            rows[names[b]][r] *= math.exp(sb * h)  # a == b: +-2h along a (or 0)
        y = self.log_obs(rows)
        out = np.zeros((self.n, y.shape[2], k, k))
        for r in range(0, len(signs), 4):
            a, b = signs[r][:2]
            pp, pm, mp, mm = y[r], y[r + 1], y[r + 2], y[r + 3]
            if a == b:  # rows: +2h, 0, 0, -2h
                v = (pp - 2 * y[-1] + mm) / (4 * h * h)
            else:
                v = (pp - pm - mp + mm) / (4 * h * h)
            out[:, :, a, b] = out[:, :, b, a] = v
        return out

    def tension_jacobian(self, values: dict) -> np.ndarray:
        """d observables / d ln N at ``values`` (direct beam solves): (n, d)."""
        model = BoltModel(self.config.replace_parameters(**values))
        out = []
        for sign in (1, -1):
            m = model.modes(self.tension_N * math.exp(sign * _TENSION_H), self.n_modes)
            cols = [np.log(m.frequency_hz[k - 1]) for k in self.modes]
            out.append(np.column_stack(cols + [np.log(m.damping_ratio[0])]))
        return (out[0] - out[1]) / (2 * _TENSION_H)


def _design(obs: _Observables, values: dict, effects: list[str], modes: list[int],
            bolt_values=None, groups=None):
    """Z (n, d, q): how each random-effect component moves each observable at each row.

    With ``bolt_values`` (one coefficient dict per bolt) and ``groups`` (each bolt's rows),
    the columns of the coefficient effects (Eq. 20) are those of each bolt at its own
    coefficients (the conditional linearisation point)."""
    n, d = obs.n, len(modes) + 1
    z = np.zeros((n, d, len(effects)))
    jt = jk = None
    coef = [COEFFICIENT_EFFECTS[e] for e in effects if e in COEFFICIENT_EFFECTS]
    if coef:
        if bolt_values is None:
            jk = obs.jacobian(values, coef)  # k_n = c1 tanh(c2 p)/(1 + c3 e^-c4p): Eq. (20)
        else:
            jk = np.zeros((n, d, len(coef)))
            for vb, rows in zip(bolt_values, groups, strict=True):
                jk[rows] = obs.jacobian(vb, coef)[rows]
    for q, eff in enumerate(effects):
        if eff == "ln_w0_scale":
            z[:, :-1, q] = 1.0
        elif eff.startswith("mode_"):
            z[:, modes.index(int(eff[5:])), q] = 1.0
        elif eff == "ln_tension_scale":
            jt = obs.tension_jacobian(values) if jt is None else jt
            z[:, :, q] = jt
        elif eff in COEFFICIENT_EFFECTS:
            z[:, :, q] = jk[..., coef.index(COEFFICIENT_EFFECTS[eff])]
        elif eff == "ln_damping_scale":
            z[:, -1, q] = 1.0
    return z


def _loss_weight(loss: str, z2: np.ndarray) -> np.ndarray:
    """IRLS weight rho'(z) of scipy's least-squares losses at z = (r / f_scale)^2."""
    if loss == "linear":
        return np.ones_like(z2)
    if loss == "soft_l1":
        return 1.0 / np.sqrt(1.0 + z2)
    if loss == "huber":
        return np.where(z2 <= 1.0, 1.0, 1.0 / np.sqrt(np.maximum(z2, 1.0)))
    return 1.0 / (1.0 + z2)  # cauchy


@dataclass
class _Fit:
    """State of one marginal-likelihood fit."""

    x: np.ndarray
    values: dict
    cov: np.ndarray  # Sigma (q, q): diag sigma^2 and the geometric pair's covariance
    tap: np.ndarray
    nll: float
    z: np.ndarray
    n_iter: int

    @property
    def sigma(self) -> np.ndarray:
        """Random-effect stds (q,), log units."""
        return np.sqrt(np.diag(self.cov))


class _Problem:
    """Cells, bolts and the marginal likelihood of the hierarchical model."""

    def __init__(self, obs, y, bolts, names, base_values, effects, modes, fixed_sigma=None):
        self.obs, self.y, self.names = obs, y, list(names)
        self.base_values = dict(base_values)
        self.effects, self.modes = effects, modes
        self.groups = [np.flatnonzero(bolts == b) for b in dict.fromkeys(bolts.tolist())]
        self.fixed_sigma = fixed_sigma
        # The correlated geometric pair (indices in effects), or None.
        self.pair = ((effects.index("ln_w0_scale"), effects.index("ln_tension_scale"))
                     if CORRELATED_GEOMETRY and "ln_w0_scale" in effects
                     and "ln_tension_scale" in effects else None)
        # The one-bolt default keeps the pair uncorrelated: the same tolerances give about
        # -0.84, which narrows the mode-1 spread by cancellation, and a default that cannot be
        # checked against the data must not lean on a cancellation.
        self.fixed_cov = (None if fixed_sigma is None
                          else self.cov_matrix(np.asarray(fixed_sigma, float), 0.0))
        self.weight = np.ones_like(y)
        self.mask = np.isfinite(y)
        self.theta_prior = np.array([math.log(self.base_values[n]) for n in self.names])
        self.row_bolt = np.zeros(y.shape[0], int)
        for b, rows in enumerate(self.groups):
            self.row_bolt[rows] = b
        # Conditional linearisation: each bolt's current mode of its random effect, and the
        # coefficient effects (index in effects, coefficient name of Eq. 20).
        self.coef_effects = [(q, COEFFICIENT_EFFECTS[e]) for q, e in enumerate(effects)
                             if e in COEFFICIENT_EFFECTS]
        self.delta_hat = np.zeros((len(self.groups), len(effects)))
        self.correction = np.zeros_like(y)  # Z_nl delta_hat_nl of each row

    @property
    def conditional(self) -> bool:
        """True when some bolt is linearised away from the type's mean coefficients."""
        return bool(self.coef_effects) and bool(np.any(self.delta_hat[:, [q for q, _ in
                                                                        self.coef_effects]]))

    def bolt_values(self, values) -> list[dict]:
        """Each bolt's coefficients at its conditional mode: c_j exp(delta_hat_bj)."""
        out = []
        for b in range(len(self.groups)):
            vb = dict(values)
            for q, c in self.coef_effects:
                vb[c] = values.get(c, self.obs.fixed[c]) * math.exp(self.delta_hat[b, q])
            out.append(vb)
        return out

    def linearise(self, values) -> np.ndarray:
        """Z (n, d, q) at the current conditional modes; sets the rows' correction
        ``Z_nl delta_hat_nl`` (the marginal mean is ``g(theta + delta_hat) - Z delta_hat``
        for the coefficient effects)."""
        if not self.conditional:
            self.correction = np.zeros_like(self.y)
            return _design(self.obs, values, self.effects, self.modes)
        z = _design(self.obs, values, self.effects, self.modes, self.bolt_values(values),
                    self.groups)
        nl = [q for q, _ in self.coef_effects]
        self.correction = np.einsum("ndq,nq->nd", z[:, :, nl],
                                    self.delta_hat[self.row_bolt][:, nl])
        return z

    def cov_matrix(self, sigma, rho: float = 0.0) -> np.ndarray:
        """Sigma (q, q) from the stds ``sigma`` and the geometric pair's correlation."""
        cov = np.diag(np.asarray(sigma, float) ** 2)
        if self.pair is not None:
            i, j = self.pair
            cov[i, j] = cov[j, i] = rho * sigma[i] * sigma[j]
        return cov

    @staticmethod
    def precision(cov) -> np.ndarray:
        """Sigma^-1 through the correlation matrix (stds floored: a vanished effect is 0)."""
        sd = np.sqrt(np.maximum(np.diag(cov), 1e-24))
        return np.linalg.inv(cov / np.outer(sd, sd)) / np.outer(sd, sd)

    def mode_objective(self, values, delta, cov, tap, z) -> np.ndarray:
        """Each bolt's conditional objective at ``delta`` (n_bolts, q): -ln p(y_b, delta_b)
        up to a constant, ``sum r^2 / (2 s^2 / w) + delta^T Sigma^-1 delta / 2``, with the
        coefficient effects through g itself and the others through Z (``z``)."""
        nl = [q for q, _ in self.coef_effects]
        lin = [q for q in range(len(self.effects)) if q not in nl]
        rows = {n: np.repeat(float(values.get(n, v)), len(self.groups))
                for n, v in self.obs.fixed.items()}
        for q, c in self.coef_effects:
            rows[c] = rows[c] * np.exp(delta[:, q])
        g = self.obs.log_obs(rows)[self.row_bolt, np.arange(self.y.shape[0])]
        g = g + np.einsum("ndq,nq->nd", z[:, :, lin], delta[self.row_bolt][:, lin])
        with np.errstate(invalid="ignore"):
            cell = np.where(self.mask, (self.y - g) ** 2 * self.weight / tap[None] ** 2, 0.0)
        cell = np.where(np.isfinite(cell), cell, 1e30)
        out = 0.5 * np.bincount(self.row_bolt, weights=cell.sum(axis=1),
                                minlength=len(self.groups))
        return out + 0.5 * np.einsum("bq,qr,br->b", delta, self.precision(cov), delta)

    def update_modes(self, x, z, steps: int = _MODE_STEPS) -> np.ndarray:
        """Gauss-Newton steps of each bolt's conditional mode of delta_b given its cells
        (Sigma, tap stds and theta of ``x``), each step halved (up to 5 times) until it
        lowers that bolt's conditional objective (:meth:`mode_objective`): near-collinear
        boundary directions otherwise overshoot to the clip. Returns the Z at the modes."""
        theta, cov, tap = self.unpack(x)
        values = self.values_of(theta)
        nl = [q for q, _ in self.coef_effects]
        for _ in range(steps):
            mean = self.mean(values)
            new = np.zeros_like(self.delta_hat)
            try:
                terms = self.bolt_terms(mean, cov, tap, z)
            except np.linalg.LinAlgError:
                break
            for b, (_, _, r, zb, cf) in enumerate(terms):
                new[b] = cov @ (zb.T @ cho_solve(cf, r))
            new[:, nl] = np.clip(new[:, nl], -_DELTA_MAX, _DELTA_MAX)
            old = self.delta_hat
            j_old = self.mode_objective(values, old, cov, tap, z)
            step = new - old
            for _ in range(6):
                cand = old + step
                worse = self.mode_objective(values, cand, cov, tap, z) > j_old
                if not np.any(worse):
                    break
                step[worse] *= 0.5
            else:
                cand = np.where(worse[:, None], old, cand)
            self.delta_hat = cand
            z = self.linearise(values)
        return z

    def recentre(self, x, bounds) -> np.ndarray:
        """Move the bolts' mean conditional mode of each coefficient effect into the type's
        coefficient (theta_c + mean_b delta_bc, delta_bc - mean): every bolt's coefficients
        and fit are unchanged, and Sigma no longer has to hold a shift common to all bolts.

        Why: along the nearly flat ln c1 / ln c3 direction theta stayed put while all five
        bolts' modes moved alike (+1.06 and +1.2 in every bolt of a world without any boundary
        variation), and Sigma took the shift as a spread of 1.1-1.2 (docs/population.md)."""
        x = np.array(x, float)
        for q, c in self.coef_effects:
            if c not in self.names:
                continue
            i = self.names.index(c)
            lo, hi = bounds[i]
            shift = float(np.clip(np.mean(self.delta_hat[:, q]), lo - x[i], hi - x[i]))
            x[i] += shift
            self.delta_hat[:, q] -= shift
        return x

    def jac(self, values, names) -> np.ndarray:
        """d mean / d ln(names) at every row (n, d, k), each bolt at its conditional mode."""
        if not self.conditional:
            return self.obs.jacobian(values, names)
        out = np.zeros((self.y.shape[0], self.y.shape[1], len(names)))
        for vb, rows in zip(self.bolt_values(values), self.groups, strict=True):
            out[rows] = self.obs.jacobian(vb, names)[rows]
        return out

    def values_of(self, theta) -> dict:
        """Coefficients dict for log-parameters ``theta`` of ``names``."""
        out = dict(self.base_values)
        out.update({n: math.exp(t) for n, t in zip(self.names, theta, strict=True)})
        return out

    @property
    def n_spread(self) -> int:
        """Spread parameters in the optimiser vector: ln sigma (q) and atanh(rho) of the
        geometric pair (0 with a fixed Sigma)."""
        if self.fixed_sigma is not None:
            return 0
        return len(self.effects) + (self.pair is not None)

    def unpack(self, x):
        """(theta, Sigma (q, q), tap std (d,)) from the optimiser vector."""
        k, q = len(self.names), len(self.effects)
        theta = x[:k]
        if self.fixed_sigma is not None:
            return theta, self.fixed_cov, np.exp(x[k:])
        rho = math.tanh(x[k + q]) if self.pair is not None else 0.0
        return theta, self.cov_matrix(np.exp(x[k:k + q]), rho), np.exp(x[k + self.n_spread:])

    def _cells(self, b):
        """Bolt ``b``'s rows and its mask of cells in the fit (rows (r,), mask (r, d))."""
        rows = self.groups[b]
        m = self.mask[rows]
        return rows, m

    def bolt_terms(self, mean, cov, tap, z):
        """Per bolt: (rows, mask, residual cells, Z cells, Cholesky of V = Z Sigma Z^T + D)."""
        out = []
        for b in range(len(self.groups)):
            rows, m = self._cells(b)
            r = (self.y[rows] - mean[rows])[m]
            zb = z[rows][m]  # (c, q)
            var = (tap[None, :] ** 2 / self.weight[rows])[m]
            v = zb @ cov @ zb.T + np.diag(var)
            out.append((rows, m, r, zb, cho_factor(v, lower=True)))
        return out

    def spread_statistics(self, fit) -> tuple[np.ndarray, np.ndarray]:
        """Each bolt's sufficient statistics of the spread at the fit (theta, tap stds,
        weights and linearisation held): ``A_b = Z_b^T D_b^-1 Z_b`` (n_bolts, q, q) and
        ``b_b = Z_b^T D_b^-1 r_b`` (n_bolts, q), D the cells' tap variances (log units)."""
        mean = self.mean(fit.values)
        a, b = [], []
        for bolt in range(len(self.groups)):
            rows, m = self._cells(bolt)
            r = (self.y[rows] - mean[rows])[m]
            zb = fit.z[rows][m]
            var = (fit.tap[None, :] ** 2 / self.weight[rows])[m]
            a.append(zb.T @ (zb / var[:, None]))
            b.append(zb.T @ (r / var))
        return np.array(a), np.array(b)

    def nll(self, x, z, grad: bool = False):
        """Negative log marginal likelihood (delta_b integrated out) and, with ``grad``, its
        gradient in ``x`` (Z held fixed: the linearisation point of this round)."""
        theta, cov, tap = self.unpack(x)
        values = self.values_of(theta)
        mean = self.mean(values)
        bad = (1e30, np.zeros_like(x)) if grad else 1e30
        if not np.all(np.isfinite(mean[self.mask])):
            return bad
        k, q = len(self.names), len(self.effects)
        if grad and k:
            jac = self.jac(values, self.names)  # (n, d, k)
        g_theta, g_tap = np.zeros(k), np.zeros(tap.size)
        g_cov = np.zeros((q, q))  # Z^T (V^-1 - alpha alpha^T) Z summed over bolts: 2 dnll/dSigma
        total = 0.0
        try:
            terms = self.bolt_terms(mean, cov, tap, z)
        except np.linalg.LinAlgError:
            return bad
        for rows, m, r, zb, cf in terms:
            alpha = cho_solve(cf, r)
            total += np.sum(np.log(np.diag(cf[0]))) + 0.5 * r @ alpha
            if not grad:
                continue
            vinv = cho_solve(cf, np.eye(r.size))
            # d nll / dV = (V^-1 - alpha alpha^T) / 2
            if k:
                g_theta -= jac[rows][m].T @ alpha  # d mean / d theta = J
            if self.fixed_sigma is None:
                za = zb.T @ alpha
                g_cov += zb.T @ (vinv @ zb) - np.outer(za, za)
            obs_idx = np.nonzero(m)[1]
            var = (tap[None, :] ** 2 / self.weight[rows])[m]
            g_cell = var * (np.diag(vinv) - alpha**2)
            g_tap += np.bincount(obs_idx, weights=g_cell, minlength=tap.size)
        dev = (theta - self.theta_prior) / PRIOR_LOG_STD
        total += 0.5 * float(dev @ dev)
        g_theta += dev / PRIOR_LOG_STD
        if not grad:
            return float(total)
        parts = [g_theta]
        if self.fixed_sigma is None:
            # Sigma_ij = rho_ij sigma_i sigma_j: d nll / d ln sigma_i = sum_j G_ij Sigma_ij;
            # rho = tanh(u): d nll / du = G_ij (1 - rho^2) sigma_i sigma_j for the pair.
            parts.append(np.sum(g_cov * cov, axis=1))
            if self.pair is not None:
                i, j = self.pair
                sd_i, sd_j = math.sqrt(cov[i, i]), math.sqrt(cov[j, j])
                rho = cov[i, j] / (sd_i * sd_j)
                parts.append(np.array([g_cov[i, j] * (1 - rho**2) * sd_i * sd_j]))
        parts.append(g_tap)
        return float(total), np.concatenate(parts)

    def mean(self, values) -> np.ndarray:
        """Marginal mean at every row (n, d): g(N; values), or with conditional modes
        ``g(N; values + delta_hat_b) - Z_b delta_hat_b`` (bolt b's rows)."""
        if not self.conditional:
            return self.obs.log_obs({n: np.array([v]) for n, v in values.items()})[0]
        rows = self.bolt_values(values)
        stacked = {n: np.array([vb[n] for vb in rows]) for n in rows[0]}
        g = self.obs.log_obs(stacked)  # (n_bolts, n, d)
        return g[self.row_bolt, np.arange(self.y.shape[0])] - self.correction


def _initial_x(problem, free_map, values0, sigma0, tap0):
    """Optimiser start: ln coefficients clipped into their bounds, ln sigma, ln tap std."""
    theta0 = [min(max(math.log(values0[n]), free_map[n].log_bounds[0] + 1e-9),
                  free_map[n].log_bounds[1] - 1e-9) for n in problem.names]
    parts = [np.array(theta0)]
    if problem.fixed_sigma is None:
        floor = np.array([_SIGMA_FLOOR.get(e, _SIGMA_BOUNDS[0]) for e in problem.effects])
        parts.append(np.log(np.clip(sigma0, floor, _SIGMA_BOUNDS[1])))
        if problem.pair is not None:
            parts.append(np.zeros(1))  # atanh(rho): start uncorrelated
    parts.append(np.log(np.clip(tap0, *_TAP_BOUNDS)))
    return np.concatenate(parts)


def _bounds(problem, free_map):
    """L-BFGS-B bounds of the optimiser vector (ln coefficients, ln sigma, ln tap std)."""
    # The type's coefficients keep only their config bounds. A range about the least-squares
    # start (it was +-2 in ln) held c3 below 7.6 where the bolts had 25.7: the pooled mode-1
    # start cannot see c3, and the bolts' random effects then carried the whole shift as a
    # spread of 1.2 (docs/population.md).
    b = [tuple(free_map[n].log_bounds) for n in problem.names]
    if problem.fixed_sigma is None:
        b += [(math.log(_SIGMA_FLOOR.get(e, _SIGMA_BOUNDS[0])), math.log(_SIGMA_BOUNDS[1]))
              for e in problem.effects]
        if problem.pair is not None:
            b.append((-math.atanh(_RHO_BOUND), math.atanh(_RHO_BOUND)))
    b += [tuple(math.log(v) for v in _TAP_BOUNDS)] * problem.y.shape[1]
    return b


def _fit_once(problem, x0, bounds, n_relinearise=None) -> _Fit:
    """Maximise the marginal likelihood from ``x0``, re-linearising Z after each round.

    With ``CONDITIONAL_LINEARISATION`` and coefficient effects, each round ends with
    Gauss-Newton steps of every bolt's conditional mode, and the next round linearises g
    about ``theta + delta_hat_b`` (first-order conditional estimation): the bolt-to-bolt
    spread of c1..c4 is tens of percent, where g is not linear about the type's mean."""
    conditional = CONDITIONAL_LINEARISATION and bool(problem.coef_effects)
    rounds = n_relinearise or (_MAX_ROUNDS if conditional else 2)
    x = np.array(x0, float)
    n_iter = 0
    # Each round's objective is that of its own linearisation, so a round can end worse than
    # it began (re-linearised about new modes). Keep the best state seen: without this, the
    # outlier passes swung the nll by +-1000 between passes (docs/population.md).
    z = problem.linearise(problem.values_of(problem.unpack(x)[0]))
    best = (math.inf, x, problem.delta_hat.copy())  # the first round is always taken
    for _ in range(rounds):
        res = minimize(problem.nll, x, args=(z, True), jac=True, method="L-BFGS-B",
                       bounds=bounds, options={"maxiter": 500})
        x, n_iter = res.x, n_iter + res.nit
        if conditional:
            theta, _, _ = problem.unpack(x)
            problem.update_modes(x, problem.linearise(problem.values_of(theta)))
            x = problem.recentre(x, bounds)
        z = problem.linearise(problem.values_of(problem.unpack(x)[0]))
        current = problem.nll(x, z)
        logger.debug("round: nll %.2f after %d iterations", current, res.nit)
        gain = best[0] - current
        if gain > 0:
            best = (current, x, problem.delta_hat.copy())
        if not gain > _ROUND_TOL:
            break
    nll, x, problem.delta_hat = best
    theta, cov, tap = problem.unpack(x)
    values = problem.values_of(theta)
    z = problem.linearise(values)  # the correction of the kept modes
    return _Fit(x, values, np.array(cov), np.array(tap), nll, z, n_iter)


def _fit_structures(problem, x0, bounds):
    """The first fit three ways: the geometric pair held uncorrelated, freed from that fit,
    and free from the start; the highest marginal likelihood wins (same cells and weights,
    so the three are comparable).

    The correlated model nests the uncorrelated one, but its fit does not always reach the
    nested optimum: with FOCE the objective moves with each round's linearisation, and in a
    boundary-dominated world the free correlation led collinear boundary effects to their
    bounds (nll -1730 against -1954 held; docs/population.md). Returns the fit and the
    bounds of the later passes (the correlation stays held when the held fit won)."""
    u = len(problem.names) + len(problem.effects)
    held = list(bounds)
    held[u] = (0.0, 0.0)
    x_held = np.array(x0, float)
    x_held[u] = 0.0
    start = problem.delta_hat.copy()
    candidates = []  # (fit, its conditional modes, the bounds of the later passes)
    fit = _fit_once(problem, x_held, held)
    candidates.append((fit, problem.delta_hat.copy(), held))
    # Freed from the held optimum (never worse than it: _fit_once keeps its best state) ...
    fit = _fit_once(problem, fit.x, bounds)
    candidates.append((fit, problem.delta_hat.copy(), bounds))
    # ... and free from the start.
    problem.delta_hat = start
    candidates.append((_fit_once(problem, x0, bounds), problem.delta_hat.copy(), bounds))
    logger.debug("geometric pair: nll held %.2f, freed %.2f, free %.2f",
                 *(c[0].nll for c in candidates))
    fit, modes, later = min(candidates, key=lambda c: c[0].nll)  # ties: the first
    problem.delta_hat = modes
    problem.linearise(fit.values)
    return fit, later


def _conditional_residuals(problem, fit):
    """Residuals with each bolt's BLUP random effect removed (n, d; NaN where no cell),
    and the BLUPs (n_bolts, q)."""
    mean = problem.mean(fit.values)
    out = np.full(problem.y.shape, np.nan)
    blups = []
    for rows, _, r, zb, cf in problem.bolt_terms(mean, fit.cov, fit.tap, fit.z):
        delta = fit.cov @ (zb.T @ cho_solve(cf, r))  # E[delta_b | y_b]
        blups.append(delta)
        out[rows] = problem.y[rows] - mean[rows] - fit.z[rows] @ delta
    return out, np.array(blups)


def _mad_scale(r):
    """MAD_TO_STD x median absolute deviation (robust std) of ``r``."""
    return MAD_TO_STD * float(np.median(np.abs(r - np.median(r))))


def _robust_z(resid, tension_N, rows_per_bin: int = 10):
    """Residual over the robust scale of its column: the larger of the column's MAD scale
    and that of its tension bin (about ``rows_per_bin`` neighbouring tensions).

    The local scale is there because the model's misfit can grow at some tensions (low
    tension: the boundary), where every bolt deviates alike; an outlier is a cell that
    differs from the other bolts at about the same tension.
    """
    z = np.full(resid.shape, np.nan)
    n_bins = max(1, resid.shape[0] // rows_per_bin)
    order = np.argsort(tension_N, kind="stable")
    for j in range(resid.shape[1]):
        ok = np.isfinite(resid[:, j])
        if ok.sum() < 3:
            continue
        overall = _mad_scale(resid[ok, j])
        for b in np.array_split(order, n_bins):
            sel = b[ok[b]]
            if sel.size == 0:
                continue
            r = resid[sel, j]
            scale = max(overall, _mad_scale(r) if sel.size >= 5 else 0.0)
            if scale > 0:
                z[sel, j] = (r - np.median(resid[ok, j])) / scale
    return z


def _isolated(flags, groups, misfits, share: float = 0.25):
    """Keep only isolated flags: when more than ``share`` (and more than 2) of one bolt's
    cells of a column are beyond the threshold, that bolt deviates from the model's structure
    there (a misfit of the bolt, recorded in ``misfits``), not a bad row, and none of them
    is flagged."""
    out = flags.copy()
    for b, rows in enumerate(groups):
        counts = flags[rows].sum(axis=0)
        for j in np.flatnonzero((counts > 2) & (counts > share * rows.size)):
            out[rows, j] = False
            misfits[(b, j)] = int(counts[j])
    return out


def _fisher_info(problem, fit, names):
    """Fisher information of the marginal likelihood in the log-coefficients ``names``."""
    if not names:
        return np.zeros((0, 0))
    jac = problem.jac(fit.values, names)  # (n, d, k)
    mean = problem.mean(fit.values)
    info = np.zeros((len(names), len(names)))
    for rows, m, _, _, cf in problem.bolt_terms(mean, fit.cov, fit.tap, fit.z):
        jb = jac[rows][m]  # (c, k)
        info += jb.T @ cho_solve(cf, jb)
    return info


@dataclass
class PopulationCalibration:
    """Hierarchical calibration of a bolt type (see the module docstring).

    Attributes
    ----------
    config : BoltConfig
        The input config with the fitted type coefficients, the ``population`` section and
        a ``discrepancy`` equal to the mode-1 tap + bolt scatter.
    population : Population
        The tabulated spread of a new bolt (also ``config.population``).
    outliers : list of Outlier
        Flagged training cells (file, row, column, robust z).
    data : TrainingData
    least_squares : calibration.fit.CalibrationResult
        The pooled mode-1 least-squares start.
    names : list of str
        Coefficients estimated by the population fit.
    log_std : dict of float
        Standard error of ln(value) of each estimated coefficient.
    not_identified : list of str
        Coefficients fixed at their initial values (their prior spread enters mean_cov).
    random_effects : dict of float
        Most likely std of each random-effect component (log units).
    tap_std : dict of float
        Fitted tap-to-tap std of each observable (log units).
    bolt_effects : ndarray, shape (n_bolts, q)
        Each training bolt's BLUP random effect.
    bolts : list of str
    modes : list of int
    nll : float
        Final negative log marginal likelihood.
    notes : list of str
        Plain-language findings (one bolt only, outliers, unidentified coefficients).
    loss : str
    keep_outliers : bool
    elapsed_s : float
    passes : int
        Marginal-likelihood passes (until the outlier flags settle).
    spread : calibration.spread_posterior.SpreadPosterior or None
        The posterior of Sigma; its mean is the config's (None with one bolt).
    """

    config: BoltConfig
    population: Population
    outliers: list
    data: TrainingData
    least_squares: object
    names: list
    log_std: dict
    not_identified: list
    random_effects: dict
    tap_std: dict
    bolt_effects: np.ndarray
    bolts: list
    modes: list
    nll: float
    notes: list
    loss: str
    keep_outliers: bool
    elapsed_s: float
    passes: int = 1
    spread: SpreadPosterior | None = None
    extras: dict = field(default_factory=dict, repr=False)

    @property
    def n_bolts(self) -> int:
        """Distinct bolts in the training data."""
        return len(self.bolts)

    @property
    def default_between_bolt(self) -> bool:
        """True when the between-bolt spread is the one-bolt default, not fitted."""
        return self.population.default_between_bolt

    def to_pandas(self):
        """One row per fitted quantity.

        Returns
        -------
        pandas.DataFrame
            Columns ``group`` ("type coefficient", "between-bolt std" or "tap std"),
            ``name``, ``value`` (the coefficient in its config unit, or a std in log units)
            and ``log_std`` (standard error of ln value; NaN for the stds).
        """
        import pandas as pd

        rows = [{"group": "type coefficient", "name": n,
                 "value": float(self.config.parameters()[n]),
                 "log_std": float(self.log_std.get(n, math.nan))}
                for n in self.names + self.not_identified]
        rows += [{"group": "between-bolt std", "name": n, "value": float(v),
                  "log_std": math.nan} for n, v in self.random_effects.items()]
        rows += [{"group": "tap std", "name": n, "value": float(v), "log_std": math.nan}
                 for n, v in self.tap_std.items()]
        return pd.DataFrame(rows)

    def to_dict(self) -> dict:
        """JSON-ready summary.

        Returns
        -------
        dict
            Plain data of :func:`calibration.report.population_dict`: coefficients (config
            units), stds (log units), tensions (kN), outliers, notes and ``elapsed_s`` (s).
        """
        from .report import population_dict

        return population_dict(self)

    def summary(self) -> str:
        """Readable text summary with the cross-mode covariance.

        Returns
        -------
        str
            Multi-line text of :func:`calibration.report.population_summary` (tensions in
            kN, stds in log units, the run time in s).
        """
        from .report import population_summary

        return population_summary(self)


def _progress(progress, done, total, message):
    """Report stage ``done`` of ``total`` to the ``progress`` callback and the log."""
    if progress is not None:
        progress(done, total, message)
    logger.info("population calibration: %s", message)


def _observation_matrix(data: TrainingData, modes):
    """(n, d) observables: ln f of each mode, ln zeta_1; NaN where absent."""
    cols = [np.log(data.frequency(k)) for k in modes] + [np.log(data.damping_ratio)]
    return np.column_stack(cols)


def _columns(modes):
    """CSV column names of the observables of ``modes``: frequencies, then damping."""
    return [frequency_column(k) for k in modes] + [damping_column(1)]


def boundary_effects(config: BoltConfig) -> tuple[str, ...]:
    """The boundary random effects of the fit: the config's ``calibration.boundary_effects``
    (validated on load) in ``RANDOM_EFFECTS`` order, else all four
    (``estimator.model.config.BOUNDARY_EFFECT_NAMES``).

    Parameters
    ----------
    config : BoltConfig

    Returns
    -------
    tuple of str
    """
    chosen = (config.calibration or {}).get("boundary_effects")
    return tuple(e for e in BOUNDARY_EFFECT_NAMES if chosen is None or e in chosen)


def _box(values, log_bounds, boundary):
    """Lowest and highest c1..c4 the tables must cover: the config bounds of the fitted ones
    (``log_bounds``: name -> (ln lo, ln hi)), the values of the others, each widened by
    _DELTA_MAX for the boundary random effects ``boundary``."""
    lo, hi = {}, {}
    for c in ("c1", "c2", "c3", "c4"):
        r = _DELTA_MAX if any(COEFFICIENT_EFFECTS[e] == c for e in boundary) else 0.0
        a, b = log_bounds.get(c, (math.log(values[c]), math.log(values[c])))
        lo[c], hi[c] = math.exp(a - r), math.exp(b + r)
    return lo, hi


def _grid(config: BoltConfig) -> np.ndarray:
    """Tension grid (N) of the population section: geometric over the config's range."""
    lo, hi = config.tension_range_N
    return np.geomspace(max(lo, 0.01 * hi), hi, GRID_POINTS)


def _initial_spread(problem, values):
    """Start values of the random-effect stds and the tap stds from the pooled residuals."""
    resid = problem.y - problem.mean(values)
    bolt_means = np.array([np.nanmean(resid[g], axis=0) for g in problem.groups])
    within = np.concatenate([resid[g] - bolt_means[i] for i, g in enumerate(problem.groups)])
    with np.errstate(invalid="ignore"):
        tap = np.nanstd(within, axis=0)
        between = (np.nanstd(bolt_means, axis=0) if len(problem.groups) > 1
                   else np.zeros(resid.shape[1]))
    tap = np.where(np.isfinite(tap) & (tap > 0), tap, 1e-3)
    between = np.where(np.isfinite(between), between, 0.0)
    common = max(float(np.nanmin(between[:-1])), 1e-4)
    start = {"ln_w0_scale": common, "ln_tension_scale": 0.01, "ln_kn_scale": 0.05,
             "ln_kn_onset": 0.05, "ln_kn_softening": 0.05, "ln_kn_recovery": 0.05,
             "ln_damping_scale": max(float(between[-1]), 0.01)}
    sigma = [start.get(e, max(0.3 * common, 1e-4)) for e in problem.effects]
    return np.array(sigma), tap


def _population_modes(config: BoltConfig, data: TrainingData, notes: list[str]) -> list[int]:
    """Modes with enough rows and bolts to join the population; notes the ones left out."""
    modes = [k for k in data.modes_present(MIN_MODE_ROWS, MIN_MODE_BOLTS)
             if k <= config.n_modes]
    dropped = [k for k in data.modes_present(1, 1) if k not in modes]
    if dropped:
        notes.append(f"mode(s) {', '.join(map(str, dropped))} left out of the population: "
                     f"need >= {MIN_MODE_ROWS} rows from >= {MIN_MODE_BOLTS} bolts "
                     f"(and <= n_modes = {config.n_modes})")
    return modes


def _least_squares_start(config: BoltConfig, data: TrainingData, rng):
    """The pooled mode-1 least-squares start (:func:`calibration.fit.calibrate`)."""
    # The start is a plain (linear-loss) pooled fit weighted by the default discrepancy: it
    # then depends on the data and the initial values only, not on the config's current
    # discrepancy, so recalibrating a calibrated config reproduces its result.
    return calibrate(dataclasses.replace(config, discrepancy=Discrepancy()), data, rng=rng,
                     loss="linear")


#: Below this many bolts the report says that a new bolt's spread is likely underestimated.
FEW_BOLTS = 10


def _note_few_bolts(n_bolts: int, modes, notes: list[str]) -> None:
    """Note that 2..FEW_BOLTS-1 bolts can still be overconfident where the higher modes rely
    on the spread (measured on SYNTHETIC physical populations, docs/population.md "Session
    8")."""
    if 2 <= n_bolts < FEW_BOLTS and len(modes) > 1:
        notes.append(
            f"{n_bolts} bolts: a few bolts resemble each other more than the population does. "
            "The spread of a new bolt uses the posterior mean of the between-bolt covariance "
            "for that reason, but on SYNTHETIC populations of the shipped types, 5-bolt "
            "calibrations still gave modes 1-3 90 % intervals (with the cross-validated gate) "
            "that held 84-97 % of new bolts over a tightening sequence and 57-100 % at its "
            "first step (about 1.3 kN), where mode 1 alone held 87-100 %; more bolts, or "
            "--lowest-mode-only, are the conservative choices")


def _note_one_bolt(bolts, notes: list[str]) -> None:
    """Warn and note that one bolt only gets the between-bolt default from tolerances."""
    msg = (f"ONE BOLT ONLY ({bolts[0]!r}): the bolt-to-bolt spread cannot be estimated "
           "from the data; the documented conservative default from tolerances "
           "(E, rho 1 %, l 1 %, d 0.5 %, boundary x1.6, damping 30 %) is used instead")
    logger.warning(msg)
    notes.append(msg)


def _effects(modes: list[int], boundary) -> list[str]:
    """Random-effect components of the fit (boundary effects ``boundary``), in
    ``RANDOM_EFFECTS`` order."""
    effects = ["ln_w0_scale"]
    if len(modes) > 1:
        effects += [f"mode_{k}" for k in modes]
    effects += ["ln_tension_scale", *boundary, "ln_damping_scale"]
    return effects


def _build_problem(config: BoltConfig, data: TrainingData, ls, effects, modes, one_bolt):
    """The marginal-likelihood problem about the least-squares start, and its table box."""
    names = [f.name for f in ls.free]
    fixed_sigma = (np.array([DEFAULT_SIGMA["mode_k" if e.startswith("mode_") else e]
                             for e in effects]) if one_bolt else None)
    box = _box(config.replace_parameters(**ls.values).parameters(),
               {f.name: f.log_bounds for f in ls.free},
               [e for e in effects if e in COEFFICIENT_EFFECTS])
    obs = _Observables(config, data.tension_N, modes, box)
    y = _observation_matrix(data, modes)
    problem = _Problem(obs, y, data.test, names, dict(ls.values), effects, modes, fixed_sigma)
    return problem, box


def _fit_passes(problem, data: TrainingData, free_map, columns, *, loss, keep_outliers,
                progress, total):
    """Marginal-likelihood fits until the outlier flags and loss weights settle.

    Returns the final fit, the outliers, the bolt misfits ``{(bolt, column): cells}`` and
    the number of passes."""
    y = problem.y
    sigma0, tap0 = _initial_spread(problem, problem.base_values)
    x = _initial_x(problem, free_map, problem.base_values, sigma0, tap0)
    bounds = _bounds(problem, free_map)
    flags = np.zeros(y.shape, bool)
    misfits: dict = {}
    outliers: list[Outlier] = []
    fit = None
    passes = 0
    settled = False
    for passes in range(1, MAX_PASSES + 1):
        _progress(progress, passes, total, f"marginal-likelihood fit, pass {passes}")
        if passes == 1 and problem.n_spread > len(problem.effects):
            fit, bounds = _fit_structures(problem, x, bounds)
        else:
            fit = _fit_once(problem, x, bounds)
        x = fit.x
        resid, _ = _conditional_residuals(problem, fit)
        z = _robust_z(resid, data.tension_N)
        new_flags = _isolated(np.isfinite(z) & (np.abs(z) > OUTLIER_Z), problem.groups,
                              misfits)
        weights = _loss_weight(loss, (np.nan_to_num(resid) / (ROBUST_F_SCALE * fit.tap)) ** 2)
        weights = np.where(np.isfinite(resid), weights, 1.0)
        changed = not np.array_equal(new_flags, flags)
        flags = new_flags
        outliers = [Outlier(data.where(), int(data.row(i)), columns[j], float(z[i, j]),
                            float(np.exp(y[i, j])), excluded=not keep_outliers)
                    for i, j in zip(*np.nonzero(flags), strict=True)]
        if not keep_outliers:
            problem.mask = np.isfinite(y) & ~flags
        reweight = loss != "linear" and not np.allclose(weights, problem.weight, rtol=0.05)
        problem.weight = weights
        settled = not (changed and not keep_outliers) and not reweight
        if settled:
            break
    if not settled:  # the last pass changed the cells or weights: fit once more with them
        _progress(progress, MAX_PASSES + 1, total, "final marginal-likelihood fit")
        fit = _fit_once(problem, x, bounds)
    return fit, outliers, misfits, passes


def _note_flags(bolts, columns, misfits, outliers, keep_outliers, notes: list[str]) -> None:
    """Warn and note the bolts that deviate from the model's structure and the outliers."""
    for (b, j), n in misfits.items():
        msg = (f"bolt {bolts[b]!r} deviates from the model's bolt-to-bolt structure in column "
               f"'{columns[j]}' ({n} cells beyond {OUTLIER_Z:g} robust sigma): not an outlier "
               "row; kept in the fit, its spread widens the tap std")
        logger.warning(msg)
        notes.append(msg)
    for o in outliers:
        logger.warning("outlier: %s", o)
    if outliers:
        notes.append(f"{len(outliers)} training cell(s) beyond {OUTLIER_Z:g} robust sigma: "
                     + ("kept in the fit (--keep-outliers)" if keep_outliers
                        else "left out of the fit") + "; listed below")


def _mean_uncertainty(problem, fit, all_names, notes: list[str]):
    """Covariance C of the type's ln coefficients (Fisher information plus the weak prior),
    their log stds (dict) and the coefficients the data do not identify."""
    # Uncertainty of the type's mean curves over EVERY free coefficient: the Fisher
    # information of the marginal likelihood plus a prior uniform in each log-bound box, so a
    # direction the data do not see keeps its prior spread (and its projection to modes and
    # tensions the data did not cover), while a combination they do see is pinned.
    info = _fisher_info(problem, fit, all_names)
    cov = np.linalg.inv(info + np.eye(len(all_names)) / PRIOR_LOG_STD**2)
    cov = 0.5 * (cov + cov.T)
    std_all = np.sqrt(np.maximum(np.diag(cov), 0))
    log_std = dict(zip(all_names, std_all.tolist(), strict=True))
    not_identified: list[str] = []
    for n, sd in log_std.items():
        if sd > _UNIDENTIFIED_FRACTION * PRIOR_LOG_STD:
            not_identified.append(n)
            notes.append(f"{n} is not identified by the data (log std {sd:.3g}, prior "
                         f"{PRIOR_LOG_STD:g}); its prior spread enters mean_cov")
    return cov, log_std, not_identified


def _spread_posterior(problem, fit, rng) -> SpreadPosterior | None:
    """The posterior of Sigma given the training bolts (:mod:`calibration.spread_posterior`),
    or None with one bolt (its Sigma is the documented default, not fitted).

    Priors: half-normal on each std with the one-bolt default's scale (``DEFAULT_SIGMA``), and
    uniform on the geometric pair's correlation when the fit freed it (held at 0 when the
    held structure won, :func:`_fit_structures`).

    The per-mode offsets ``mode_k`` are held at their most likely stds. They are the model's
    catch-all for a bolt's misfit of one mode, and with theta and the bolts' linearisation held
    their posterior takes up that misfit of the training bolts: in the ``parameters_large``
    world the chain moved them from 1e-5 to 1-3e-3 (the conditional objective 200 nats
    better), the boundary stds with them from 0.70 to 1.78, and the tension RMSE of new bolts
    went from 1.00x to 3.27x the world-optimal one, whose Monte Carlo of 400 bolts holds no
    such spread (docs/population.md, "Session 8").
    """
    if problem.fixed_sigma is not None or len(problem.groups) < 2:
        return None
    effects = problem.effects
    a, b = problem.spread_statistics(fit)
    pair, rho = problem.pair, 0.0
    if pair is not None:
        i, j = pair
        den = math.sqrt(fit.cov[i, i] * fit.cov[j, j])
        rho = fit.cov[i, j] / den if den > 0 else 0.0
        if rho == 0.0:  # the held structure won: keep it
            pair = None
    scale = [DEFAULT_SIGMA["mode_k" if e.startswith("mode_") else e] for e in effects]
    return sample_spread(a, b, sigma_map=fit.sigma, prior_scale=scale, rng=rng,
                         effects=tuple(effects), pair=pair, rho_map=rho,
                         fixed=[e.startswith("mode_") for e in effects])


def _second_order(gobs, values, effects, cov):
    """The second-order part of a new bolt's spread as extra factors (columns, cov, names).

    g(theta + delta) ~ g + Z delta + (1/2) delta^T H delta in the coefficient effects of Eq.
    (20). The quadratic term is a bolt's own, persistent, and uncorrelated with delta: as
    pseudo-effects eta_ab = delta_a delta_b - Sigma_ab (a <= b) with columns H_ab (1/2 H_aa on
    the diagonal) and Cov(eta_ab, eta_cd) = Sigma_ac Sigma_bd + Sigma_ad Sigma_bc (Isserlis),
    it joins the factor form, so Z Sigma Z^T still reproduces the table and the tracker keeps
    its cross-tension correlations.

    Why: at low tension f2 and f3 depend steeply and nonlinearly on the boundary. For a
    recalibrated M12x260 (10 bolts) the linearised spread held 0.035x the physical
    population's variance in one direction at 1 kN; this term gives 0.31x, a Monte Carlo
    through the beam model 0.28x (docs/population.md). The mean shift (1/2) tr(H Sigma) is
    left out: the type's mean curve is g(theta).
    """
    idx = [q for q, e in enumerate(effects) if e in COEFFICIENT_EFFECTS]
    if not idx:
        return np.zeros((gobs.n, len(gobs.modes) + 1, 0)), np.zeros((0, 0)), []
    names = [COEFFICIENT_EFFECTS[effects[q]] for q in idx]
    hess = gobs.hessian(values, names)  # (n, d, k, k)
    sc = cov[np.ix_(idx, idx)]
    pairs = [(a, b) for a in range(len(idx)) for b in range(a, len(idx))]
    cols = np.stack([0.5 * hess[:, :, a, a] if a == b else hess[:, :, a, b]
                     for a, b in pairs], axis=-1)
    eta = np.array([[sc[a, c] * sc[b, d] + sc[a, d] * sc[b, c] for c, d in pairs]
                    for a, b in pairs])
    labels = [f"{effects[idx[a]]}*{effects[idx[b]]}" for a, b in pairs]
    return cols, eta, labels


def _population_section(config: BoltConfig, problem, fit, box, cov, resid, data, *, loss,
                        n_bolts, posterior: bool = False):
    """The ``population`` section: a new bolt's spread tabulated on the tension grid, and
    the between-bolt covariance (n_grid, d, d; log units) before rounding. ``fit.cov`` is the
    Sigma of the tables (``posterior``: the posterior mean of :func:`_spread_posterior`)."""
    effects, modes, all_names = problem.effects, problem.modes, problem.names
    one_bolt = n_bolts < 2
    grid = _grid(config)
    gobs = _Observables(config, grid, modes, box)
    c_all = cov
    jg = gobs.jacobian(fit.values, all_names) if all_names else np.zeros(
        (grid.size, len(modes) + 1, 0))
    mean_cov = np.einsum("nik,kl,njl->nij", jg, c_all, jg)
    zg = _design(gobs, fit.values, effects, modes)
    cols, eta, labels = _second_order(gobs, fit.values, effects, fit.cov)
    zg = np.concatenate([zg, cols], axis=2)
    q = len(effects)
    sigma_all = np.zeros((q + len(labels), q + len(labels)))
    sigma_all[:q, :q], sigma_all[q:, q:] = fit.cov, eta
    between = np.einsum("niq,qr,njr->nij", zg, sigma_all, zg)
    mean_cov = 0.5 * (mean_cov + np.swapaxes(mean_cov, 1, 2))
    between = 0.5 * (between + np.swapaxes(between, 1, 2))
    method = ("hierarchical marginal likelihood (random effects " + ", ".join(effects)
              + f" linearised in delta; {loss} loss; {n_bolts} bolt(s))")
    if one_bolt:
        method += "; between-bolt spread = one-bolt default from tolerances"
    if posterior:
        method += ("; Sigma = its posterior mean (emcee; half-normal priors at the one-bolt "
                   "default scales; per-mode offsets at their most likely stds)")
    population = Population(
        n_bolts=n_bolts, modes=tuple(modes),
        observables=population_observables(modes, True),
        tension_kN=np.round(grid / N_PER_KN, 6), between_bolt_cov=_sig(between),
        mean_cov=_sig(mean_cov), tap_std=_sig(fit.tap), default_between_bolt=one_bolt,
        method=method,
        # The factor form: the tracker needs how a bolt's offset at one tension relates to
        # its offset at another (Z(N1) Sigma Z(N2)^T), which the covariances alone lose.
        random_effects=tuple(effects) + tuple(labels), random_effects_design=_sig(zg),
        random_effects_cov=_sig(sigma_all), mean_parameters=tuple(all_names),
        mean_design=_sig(jg), mean_parameter_cov=_sig(c_all),
        tap_persistent_share=_sig(_persistent_share(resid, data.tension_N, problem.groups)))
    return population, between


def _calibrated_config(config: BoltConfig, fit, free_map, population: Population, between):
    """The config with the fitted coefficients, the population and its mode-1 discrepancy
    (tap std and the median between-bolt variance ``between`` (n_grid, d, d), log units)."""
    disc = Discrepancy(
        frequency_rel_std=float(math.sqrt(fit.tap[0] ** 2 + np.median(between[:, 0, 0]))),
        damping_log_std=float(math.sqrt(fit.tap[-1] ** 2 + np.median(between[:, -1, -1]))))
    calibrated = config.replace_parameters(**{n: fit.values[n] for n in free_map})
    return dataclasses.replace(calibrated, discrepancy=disc, population=population)


def calibrate_population(config: BoltConfig, data: TrainingData, *, rng, loss="soft_l1",
                         keep_outliers: bool = False, progress=None) -> PopulationCalibration:
    """Calibrate a bolt type and its bolt-to-bolt spread.

    Parameters
    ----------
    config : BoltConfig
        The bolt type; its ``calibration`` section gives the free coefficients, bounds and
        multistart of the least-squares start.
    data : TrainingData
        Frequencies (Hz) of modes 1..3 and mode-1 damping at known tensions (N), one
        ``test`` label per physical bolt.
    rng : numpy.random.Generator
        For the least-squares multistart.
    loss : {"linear", "soft_l1", "huber", "cauchy"}
        Down-weighting of large residuals (iteratively reweighted marginal likelihood).
    keep_outliers : bool
        Flag cells beyond 5 robust sigma but keep them in the fit.
    progress : callable, optional
        ``progress(done, total, message)`` after each stage.

    Returns
    -------
    PopulationCalibration

    Raises
    ------
    CalibrationError
        Bad data (naming file, row, column) or an unknown loss.
    """
    t0 = time.perf_counter()
    if loss not in LOSS_NAMES:
        raise CalibrationError(f"loss must be one of {', '.join(LOSS_NAMES)}; got {loss!r}")
    data.check()
    bolts = data.tests
    n_bolts = len(bolts)
    notes: list[str] = []
    modes = _population_modes(config, data, notes)
    total = MAX_PASSES + 4
    _progress(progress, 0, total, f"least-squares start on mode 1 ({data.n_points} rows)")
    ls = _least_squares_start(config, data, rng)
    free_map = {f.name: f for f in ls.free}
    all_names = [f.name for f in ls.free]
    one_bolt = n_bolts < 2
    if one_bolt:
        _note_one_bolt(bolts, notes)
    _note_few_bolts(n_bolts, modes, notes)
    effects = _effects(modes, boundary_effects(config))
    problem, box = _build_problem(config, data, ls, effects, modes, one_bolt)
    columns = _columns(modes)
    fit, outliers, misfits, passes = _fit_passes(
        problem, data, free_map, columns, loss=loss, keep_outliers=keep_outliers,
        progress=progress, total=total)
    _note_flags(bolts, columns, misfits, outliers, keep_outliers, notes)
    resid, blups = _conditional_residuals(problem, fit)
    cov, log_std, not_identified = _mean_uncertainty(problem, fit, all_names, notes)
    est = [n for n in all_names if n not in not_identified]
    _progress(progress, total - 2, total, "sampling the posterior of the bolt-to-bolt spread")
    spread = _spread_posterior(problem, fit, np.random.default_rng(int(rng.integers(2**32))))
    # A new bolt's spread is E[Sigma | bolts], not the most likely Sigma (see
    # calibration.spread_posterior); the fit itself (theta, taps, outliers) is unchanged.
    tables = fit if spread is None else dataclasses.replace(fit, cov=spread.cov_mean)
    _progress(progress, total - 1, total, "tabulating the spread of a new bolt")
    population, between = _population_section(config, problem, tables, box, cov, resid, data,
                                               loss=loss, n_bolts=n_bolts,
                                               posterior=spread is not None)
    calibrated = _calibrated_config(config, tables, free_map, population, between)
    result = PopulationCalibration(
        config=calibrated, population=population, outliers=outliers, data=data,
        least_squares=ls, names=est, log_std=log_std, not_identified=not_identified,
        random_effects=dict(zip(effects, fit.sigma.tolist(), strict=True)),
        tap_std=dict(zip(list(population.observables), fit.tap.tolist(), strict=True)),
        bolt_effects=blups, bolts=bolts, modes=modes, nll=fit.nll, notes=notes, loss=loss,
        keep_outliers=keep_outliers, elapsed_s=time.perf_counter() - t0, passes=passes,
        spread=spread,
        extras={"conditional_residuals": resid, "effects": effects, "cov_log": cov,
                "random_effects_cov": fit.cov, "random_effects_cov_tables": tables.cov,
                "all_names": all_names, "observations": problem.y, "columns": columns})
    _progress(progress, total, total, f"done in {result.elapsed_s:.1f} s")
    return result


def _persistent_share(resid, tension_N, groups) -> np.ndarray:
    """Share of each observable's residual variance that persists between neighbouring
    tension levels of one bolt: ``rho_1 / exp(-dlnN / l)`` (clipped to [0, 1]), with rho_1
    the pooled lag-1 correlation of the within-bolt residuals (BLUP removed) in tension order
    and dlnN the mean ln-tension step between those levels (l =
    ``MISFIT_CORRELATION_LENGTH``). Tap-to-tap scatter is independent between levels; the
    bolt's misfit beyond the random effects is smooth in N (the tracker must not average it
    away over a sequence)."""
    d = resid.shape[1]
    share = np.ones(d)  # no pairs: count all of it as persistent (the tracker's safe side)
    for j in range(d):
        num = den_a = den_b = 0.0
        steps = []
        for rows in groups:
            order = rows[np.argsort(tension_N[rows], kind="stable")]
            r = resid[order, j]
            ok = np.isfinite(r[:-1]) & np.isfinite(r[1:]) & (tension_N[order][:-1] > 0)
            if not np.any(ok):
                continue
            a, b = r[:-1][ok], r[1:][ok]
            num += float(a @ b)
            den_a += float(a @ a)
            den_b += float(b @ b)
            steps.extend(np.log(tension_N[order][1:][ok] / tension_N[order][:-1][ok]))
        if den_a > 0 and den_b > 0 and steps:
            rho = num / math.sqrt(den_a * den_b)
            share[j] = rho / math.exp(-float(np.mean(steps)) / MISFIT_CORRELATION_LENGTH)
    return np.clip(share, 0.0, 1.0)


def _sig(a, digits: int = 10):
    """Round to ``digits`` significant digits (short YAML, exact round trip)."""
    a = np.asarray(a, float)
    with np.errstate(divide="ignore"):
        mag = np.where(a != 0, np.floor(np.log10(np.abs(np.where(a != 0, a, 1.0)))), 0)
    scale = 10.0 ** (digits - 1 - mag)
    return np.round(a * scale) / scale
