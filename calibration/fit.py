"""Least-squares calibration of a bolt type (paper Sections 3-4, Eqs. 19-23).

Stage 1 fits the boundary law c1..c4 (Eq. 20, through Eq. 22) to the measured lowest-mode
frequencies; stage 2 fits the damping coefficients cbar_u, cbar_theta, d_e, d_i (Eq. 19
with Eq. 23) to the measured damping ratios with the boundary fixed. ``joint=True`` then
refines everything together, weighting the two kinds of residual by their scatter.

Choices, and why
----------------
- **Residuals.** Frequency: ln(f_model / f_measured) / sigma_f (relative error); damping:
  ln(zeta_model / zeta_measured) / sigma_zeta, because damping scatter is multiplicative.
  sigma_f and sigma_zeta start from the config's ``discrepancy`` and are re-estimated from
  the residual scatter; they become the calibrated config's discrepancy.
- **Parameters in log space** within their bounds: every coefficient is positive, and
  they span orders of magnitude. A zero lower bound is replaced by 1e-10 x the upper bound.
- **Multistart.** The first start is the config's initial values, the others are drawn
  uniformly in the log-bounds box with a seeded ``numpy.random.Generator``; the lowest
  cost wins and the report says how many starts reached it.
- **Robust loss** (``loss="soft_l1"``, ``"huber"`` or ``"cauchy"``) with ``f_scale=3``:
  residuals beyond about 3 sigma (of the config's discrepancy) are down-weighted.
- **Identifiability.** The covariance of the log-parameters is s^2 (J^T J)^+ from the
  Jacobian at the optimum. A parameter whose log standard error exceeds
  ``UNIDENTIFIED_LOG_STD`` (the data cannot pin it within a factor e^2 ~ 7) is not
  constrained by the data (c1, say, once the ends are effectively clamped over the whole
  range, or one of c2, c3 that only enter as a combination). The worst such parameter is
  fixed at its initial (prior) value and the fit is repeated, until every remaining
  parameter is constrained: predictions stay stable, and the report lists the fixed ones
  plainly instead of printing a wild value.
- **Speed.** With c_u and c_theta fixed the modal quantities are tabulated per training
  tension as functions of k_n (:class:`calibration.evaluator.ModalTable`); if either is
  free the beam is solved directly at every evaluation, which is slow (a warning says so).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from estimator.constants import LOSS_NAMES, MAD_TO_STD, N_PER_KN
from estimator.exceptions import CalibrationError
from estimator.model.bolt import BoltModel, normal_stiffness
from estimator.model.config import PARAMETER_NAMES, BoltConfig, Discrepancy

from .data import TrainingData
from .evaluator import DirectEvaluator, modal_quantities, modal_table

__all__ = [
    "FreeParameter",
    "free_parameters",
    "CalibrationProblem",
    "StageResult",
    "CalibrationResult",
    "calibrate",
    "FREQUENCY_PARAMETERS",
    "DAMPING_PARAMETERS",
    "UNIDENTIFIED_LOG_STD",
]

logger = logging.getLogger(__name__)

FREQUENCY_PARAMETERS = ("c1", "c2", "c3", "c4", "c_u", "c_theta")
DAMPING_PARAMETERS = ("cbar_u", "cbar_theta", "d_e", "d_i")
#: Default free parameters: the paper's fits (c_u = c_theta = 1 and d_i = 0 stay fixed).
DEFAULT_FREE = ("c1", "c2", "c3", "c4", "cbar_u", "cbar_theta", "d_e")
DEFAULT_BOUND_FACTOR = 100.0  # default bounds: initial / 100 .. initial x 100
#: A log-parameter standard error above this means the data do not constrain it.
UNIDENTIFIED_LOG_STD = 2.0
ROBUST_F_SCALE = 3.0
_ZERO_LOWER = 1e-10  # a zero lower bound becomes this fraction of the upper bound


@dataclass(frozen=True)
class FreeParameter:
    """A coefficient the calibration estimates.

    Attributes
    ----------
    name : str
        One of :data:`estimator.model.config.PARAMETER_NAMES` (all nondimensional, Eq. 6).
    initial : float
        Starting value, and the value it is fixed at when the data do not constrain it.
    lower, upper : float
        Bounds, 0 < lower < upper.
    """

    name: str
    initial: float
    lower: float
    upper: float

    @property
    def log_bounds(self) -> tuple[float, float]:
        """(ln lower, ln upper)."""
        return math.log(self.lower), math.log(self.upper)

    @property
    def log_initial(self) -> float:
        """ln initial, clipped into the log-bounds."""
        lo, hi = self.log_bounds
        return min(max(math.log(self.initial), lo), hi)


def free_parameters(config: BoltConfig, names=None) -> list[FreeParameter]:
    """The free parameters of ``config``'s ``calibration.free_parameters`` (or the defaults).

    Parameters
    ----------
    config : BoltConfig
        The bolt config; its coefficients are the default initial values.
    names : sequence of str, optional
        Override which parameters are free (initial values and bounds from the config
        section when given there, else the defaults).

    Returns
    -------
    list of FreeParameter
        Name, initial value and positive (lower, upper) bounds of each, in the unit of the
        coefficient in the config.

    Raises
    ------
    CalibrationError
        When a free parameter has initial value 0 and no positive bounds.
    """
    section = ((config.calibration or {}).get("free_parameters") or {})
    if names is None:
        names = list(section) if section else list(DEFAULT_FREE)
    values = config.parameters()
    out = []
    for name in names:
        if name not in PARAMETER_NAMES:
            raise CalibrationError(f"unknown free parameter {name!r}; expected one of "
                                   f"{sorted(PARAMETER_NAMES)}")
        spec = section.get(name) or {}
        initial = float(spec.get("initial", values[name]))
        if "bounds" in spec:
            lo, hi = (float(v) for v in spec["bounds"])
        elif initial > 0:
            lo, hi = initial / DEFAULT_BOUND_FACTOR, initial * DEFAULT_BOUND_FACTOR
        else:
            raise CalibrationError(f"free parameter {name!r} has initial value 0: give "
                                   f"calibration.free_parameters.{name}.bounds")
        if lo <= 0:
            lo = hi * _ZERO_LOWER  # log space needs a positive lower bound
        if initial <= 0:
            initial = math.sqrt(lo * hi)
        out.append(FreeParameter(name, initial, lo, hi))
    return out


class CalibrationProblem:
    """Training data, config and a fast evaluator: predictions for many parameter rows.

    Parameters
    ----------
    config : BoltConfig
        Bolt type (geometry, material and the fixed coefficients).
    data : TrainingData
        Measured lowest-mode frequency and damping at known tensions.
    free : list of FreeParameter
        Free coefficients.
    """

    def __init__(self, config: BoltConfig, data: TrainingData, free: list[FreeParameter]):
        data.check(n_free=len(free))
        zero = data.tension_N <= 0
        if zero.any():
            i = int(np.argmax(zero))
            raise CalibrationError(f"{data.where()}: row {data.row(i)}: column "
                                   "'tension_kN': tension 0 has free ends in the model (Eq. 20: "
                                   "k_n(0) = 0); remove zero-tension points")
        self.config, self.data, self.free = config, data, list(free)
        self.names = [f.name for f in self.free]
        self.model = BoltModel(config)
        p_all = self.model.p(data.tension_N)
        self.p, self.index = np.unique(p_all, return_inverse=True)
        self.freq_scale = self.model.section.omega0_rad_s / (2 * math.pi)  # f = w0 w/2pi
        self.fixed = config.parameters()
        self.slow = any(n in ("c_u", "c_theta") for n in self.names)
        t0 = time.perf_counter()
        if self.slow:
            logger.warning("c_u or c_theta is free: the beam is solved directly at every "
                        "evaluation (slow, seconds per iteration)")
            self.evaluator = DirectEvaluator(self.p)
        else:
            self.evaluator = modal_table(self.p, self.fixed["c_u"], self.fixed["c_theta"],
                                         k_range=self._k_range())
        self.build_time_s = time.perf_counter() - t0
        self.log_f_obs = np.log(data.frequency_hz)
        self.log_z_obs = np.log(data.damping_ratio)

    def _k_range(self):
        """Lowest and highest k_n (Eq. 20) over the bounds box at each tension.

        k_n increases with c1, c2, c4 and decreases with c3.
        """
        lo, hi = {}, {}
        for c in ("c1", "c2", "c3", "c4"):
            lo[c] = hi[c] = self.fixed[c]
        for f in self.free:
            if f.name in lo:
                lo[f.name], hi[f.name] = f.lower, f.upper
        k_lo = normal_stiffness(self.p, lo["c1"], lo["c2"], hi["c3"], lo["c4"])
        k_hi = normal_stiffness(self.p, hi["c1"], hi["c2"], lo["c3"], hi["c4"])
        return k_lo, k_hi

    def parameters(self, x, names=None) -> dict[str, np.ndarray]:
        """All coefficients for rows of log-parameters.

        Parameters
        ----------
        x : array_like, shape (m, k) or (k,)
            ln values of the coefficients ``names`` (ln of their config units).
        names : list of str, optional
            The coefficients of the columns of ``x`` (default: the free ones).

        Returns
        -------
        dict of numpy.ndarray
            Every coefficient, shape (m,) each, in its config unit: exp(x) for ``names``,
            the fixed value otherwise.
        """
        names = self.names if names is None else names
        x = np.atleast_2d(x)
        out = {k: np.full(x.shape[0], v) for k, v in self.fixed.items()}
        for i, n in enumerate(names):
            out[n] = np.exp(x[:, i])
        return out

    def predict_log(self, params: dict) -> tuple[np.ndarray, np.ndarray]:
        """Predicted mode-1 observables at every data point.

        Parameters
        ----------
        params : dict of numpy.ndarray
            Every coefficient, shape (m,) each, in its config unit (as :meth:`parameters`).

        Returns
        -------
        log_f : numpy.ndarray, shape (m, n_points)
            ln of the frequency in Hz.
        log_zeta : numpy.ndarray, shape (m, n_points)
            ln of the damping ratio (dimensionless).
        """
        omega, zeta = modal_quantities(params, self.p, self.evaluator)
        omega, zeta = omega[..., 0], zeta[..., 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            lf = np.log(omega * self.freq_scale)
            lz = np.log(zeta)
        return lf[:, self.index], lz[:, self.index]

    def with_values(self, values: dict[str, float]) -> CalibrationProblem:
        """A shallow copy whose fixed coefficients are replaced by ``values``.

        Parameters
        ----------
        values : dict of float
            Coefficients to fix, in their config units.

        Returns
        -------
        CalibrationProblem
            Sharing the data and the evaluator with this problem.
        """
        new = object.__new__(CalibrationProblem)
        new.__dict__.update(self.__dict__)
        new.fixed = {**self.fixed, **values}
        return new


@dataclass
class StageResult:
    """One least-squares fit (a stage, or the joint fit).

    Attributes
    ----------
    names : list of str
        Parameters estimated in the final round (constrained by the data).
    fixed : list of str
        Parameters the data did not constrain, fixed at their initial values.
    x : ndarray
        Optimal log-parameters of ``names``.
    cov_log : ndarray
        Covariance of ``x`` (ln units), s^2 (J^T J)^+.
    cost : float
        Final least-squares cost, 0.5 sum(rho(r^2)).
    n_starts, n_converged : int
        Multistart starts, and how many reached the best cost (within 1e-4 relative).
    nfev : int
        Residual evaluations.
    singular_values : ndarray
        Of the weighted Jacobian in the first round (all free parameters).
    first_round_log_std : dict
        Log standard error of every free parameter in the first round.
    """

    names: list[str]
    fixed: list[str]
    x: np.ndarray
    cov_log: np.ndarray
    cost: float
    n_starts: int
    n_converged: int
    nfev: int
    singular_values: np.ndarray
    first_round_log_std: dict = field(default_factory=dict)


def _jacobian_fd(fun_many, x, h=1e-6):
    """Central-difference Jacobian, evaluating all perturbed rows in one vectorised call."""
    k = x.size
    rows = np.repeat(x[None, :], 2 * k, axis=0)
    rows[np.arange(k), np.arange(k)] += h
    rows[k + np.arange(k), np.arange(k)] -= h
    r = fun_many(rows)
    return ((r[:k] - r[k:]) / (2 * h)).T


def _covariance(jac, resid, n_params, loss):
    """Covariance s^2 (J^T J)^+ of the log-parameters, and the Jacobian's singular values."""
    n = resid.size
    dof = max(n - n_params, 1)
    if loss == "linear":
        s2 = float(resid @ resid) / dof
    else:
        s2 = (MAD_TO_STD * np.median(np.abs(resid - np.median(resid)))) ** 2 * n / dof
    u, sv, vt = np.linalg.svd(jac, full_matrices=False)
    tol = sv.max() * max(jac.shape) * np.finfo(float).eps if sv.size else 0.0
    # A null direction gets a huge (not infinite: inf * 0 = nan) variance.
    inv = np.where(sv > tol, 1.0 / np.where(sv > tol, sv, 1.0) ** 2, 1e200)
    cov = (vt.T * inv) @ vt
    return s2 * cov, sv


def _least_squares(fun_many, names, free_map, x0_list, loss, max_nfev=2000):
    """Bounded least squares from every start; (best result, starts at the best cost, nfev)."""
    lo = np.array([free_map[n].log_bounds[0] for n in names])
    hi = np.array([free_map[n].log_bounds[1] for n in names])
    best, costs, nfev = None, [], 0

    def fun(x):
        """Residuals of one parameter vector."""
        return fun_many(x[None, :])[0]

    def jac(x):
        """Their central-difference Jacobian."""
        return _jacobian_fd(fun_many, x)

    for x0 in x0_list:
        x0 = np.clip(x0, lo + 1e-12, hi - 1e-12)
        try:
            res = least_squares(fun, x0, jac=jac, bounds=(lo, hi), loss=loss,
                                f_scale=ROBUST_F_SCALE if loss != "linear" else 1.0,
                                x_scale=1.0, max_nfev=max_nfev, method="trf")
        except ValueError as exc:  # non-finite residuals at a start
            logger.debug("start %s failed: %s", x0, exc)
            costs.append(np.inf)
            continue
        nfev += res.nfev
        costs.append(res.cost)
        if best is None or res.cost < best.cost:
            best = res
    if best is None:
        raise CalibrationError("least squares failed from every start (non-finite model "
                               "predictions); check the bounds of the free parameters")
    costs = np.array(costs)
    n_conv = int(np.sum(costs <= best.cost * (1 + 1e-4) + 1e-9))
    return best, n_conv, nfev


def _fit_identifiable(fun_factory, names, free_map, loss, rng, n_starts, values):
    """Fit ``names``; fix unconstrained parameters one at a time at their initial value.

    ``fun_factory(names, values)`` returns a vectorised residual function of the
    log-parameters of ``names``, other coefficients taken from ``values``.
    """
    active = list(names)
    fixed: list[str] = []
    values = dict(values)
    first_sv, first_std, total_nfev = None, {}, 0
    n_conv, n_total = 0, 0
    x_current = np.array([free_map[n].log_initial for n in active])
    first = True
    while active:
        fun_many = fun_factory(active, values)
        starts = [x_current]
        if first:
            for _ in range(max(n_starts, 1) - 1):
                starts.append(np.array([rng.uniform(*free_map[n].log_bounds) for n in active]))
        best, conv, nfev = _least_squares(fun_many, active, free_map, starts, loss)
        total_nfev += nfev
        if first:
            n_conv, n_total = conv, len(starts)
        jac = _jacobian_fd(fun_many, best.x)
        cov, sv = _covariance(jac, best.fun, len(active), loss)
        log_std = np.sqrt(np.maximum(np.diag(cov), 0.0))
        if first:
            first_sv = sv
            first_std = dict(zip(active, log_std.tolist(), strict=True))
            first = False
        worst = int(np.argmax(log_std))
        if log_std[worst] > UNIDENTIFIED_LOG_STD:
            name = active.pop(worst)
            fixed.append(name)
            values[name] = free_map[name].initial
            logger.info("%s is not constrained by the data (log std %.3g): fixed at its "
                     "initial value %.6g", name, log_std[worst], free_map[name].initial)
            x_current = np.delete(best.x, worst)
            continue
        for n, xv in zip(active, best.x, strict=True):
            values[n] = math.exp(xv)
        return StageResult(active, fixed, best.x, cov, float(best.cost), n_total, n_conv,
                           total_nfev, first_sv, first_std), values
    return StageResult([], fixed, np.zeros(0), np.zeros((0, 0)), 0.0, n_total, n_conv,
                       total_nfev, first_sv if first_sv is not None else np.zeros(0),
                       first_std), values


@dataclass
class CalibrationResult:
    """Least-squares calibration of a bolt type; see :mod:`calibration.report` for output.

    Attributes
    ----------
    config : BoltConfig
        The input config with the fitted coefficients and the estimated discrepancy.
    initial_config : BoltConfig
        The input config.
    data : TrainingData
    free : list of FreeParameter
    values : dict of float
        Fitted value of every free parameter (initial value for the unconstrained ones).
    log_std : dict of float
        Standard error of ln(value) (~ relative standard error); NaN when fixed.
    identified : dict of bool
        False for parameters the data did not constrain (fixed at initial values).
    correlation : ndarray
        Correlation matrix of the estimated (identified) parameters, in ``corr_names`` order.
    corr_names : list of str
    sigma_f : float
        Residual scatter of ln f (relative frequency scatter, dimensionless).
    sigma_zeta : float
        Residual scatter of ln zeta (dimensionless).
    scatter_by_tension : list of dict
        ``{tension_low_kN, tension_high_kN, n, sigma_f, sigma_zeta}`` in three tension bins.
    rmse_frequency_hz, rmse_damping : float
        Root-mean-square residuals (Hz; dimensionless).
    stages : dict of StageResult
        ``"frequency"``, ``"damping"`` and, for a joint fit, ``"joint"``.
    notes : list of str
        Plain-language findings (identifiability, scatter varying with tension).
    method : str
    loss : str
    elapsed_s : float
    problem : CalibrationProblem
    """

    config: BoltConfig
    initial_config: BoltConfig
    data: TrainingData
    free: list[FreeParameter]
    values: dict
    log_std: dict
    identified: dict
    correlation: np.ndarray
    corr_names: list[str]
    sigma_f: float
    sigma_zeta: float
    scatter_by_tension: list
    rmse_frequency_hz: float
    rmse_damping: float
    stages: dict
    notes: list
    method: str
    loss: str
    elapsed_s: float
    problem: CalibrationProblem = field(repr=False)
    residual_log_f: np.ndarray = field(repr=False, default=None)
    residual_log_zeta: np.ndarray = field(repr=False, default=None)
    bayes: object = None

    def to_pandas(self):
        """One row per free parameter.

        Returns
        -------
        pandas.DataFrame
            :func:`calibration.report.parameters_table`: value, initial and bounds (config
            units), standard error of ln value and whether the data identify it.
        """
        from .report import parameters_table

        return parameters_table(self)

    def to_dict(self) -> dict:
        """JSON-ready summary.

        Returns
        -------
        dict
            Plain data of :func:`calibration.report.result_dict`: coefficients (config
            units), log standard errors, scatter (log units), RMSE (Hz; dimensionless for
            damping), notes and ``elapsed_s`` (s).
        """
        from .report import result_dict

        return result_dict(self)

    def summary(self) -> str:
        """Readable text summary.

        Returns
        -------
        str
            Multi-line text of :func:`calibration.report.summary_text` (frequencies in Hz,
            tensions in kN, the run time in s).
        """
        from .report import summary_text

        return summary_text(self)


def _scatter(resid, n_params, loss):
    """Residual std (RMS, or MAD_TO_STD x MAD for a robust loss), corrected for the fitted
    parameters' degrees of freedom."""
    n = resid.size
    corr = math.sqrt(n / max(n - n_params, 1))
    if loss == "linear":
        return float(np.sqrt(np.mean(resid**2)) * corr)
    return float(MAD_TO_STD * np.median(np.abs(resid - np.median(resid))) * corr)


def _binned(tension_N, rf, rz, kf, kz, loss, n_bins=3):
    """Frequency and damping scatter in ``n_bins`` tension bins (list of dicts)."""
    order = np.argsort(tension_N, kind="stable")
    out = []
    n = tension_N.size
    for b in np.array_split(order, n_bins):
        if b.size < 3:
            continue
        out.append({"tension_low_kN": float(tension_N[b].min() / N_PER_KN),
                    "tension_high_kN": float(tension_N[b].max() / N_PER_KN), "n": int(b.size),
                    "sigma_f": _scatter(rf[b], kf * b.size / n, loss),
                    "sigma_zeta": _scatter(rz[b], kz * b.size / n, loss)})
    return out


class _ResidualFunction:
    """Vectorised weighted residuals of the log-parameters of ``names`` (others fixed)."""

    def __init__(self, problem, names, weights):
        self.problem, self.names = problem, list(names)
        self.wf, self.wz = weights

    def __call__(self, x):
        """Residual rows (m, n_residuals) for log-parameter rows ``x`` (m, len(names))."""
        prob = self.problem
        lf, lz = prob.predict_log(prob.parameters(x, self.names))
        parts = []
        if self.wf:
            parts.append((lf - prob.log_f_obs) / self.wf)
        if self.wz:
            parts.append((lz - prob.log_z_obs) / self.wz)
        r = np.concatenate(parts, axis=1)
        return np.where(np.isfinite(r), r, 1e6)


class _Residuals:
    """Residual-function factory of one stage: frequency (weight sigma_f), damping (weight
    sigma_zeta), or both (a joint fit)."""

    def __init__(self, problem, sigma_f=None, sigma_zeta=None):
        self.problem, self.weights = problem, (sigma_f, sigma_zeta)

    def __call__(self, names, values):
        """The residual function of ``names`` with the other coefficients at ``values``."""
        return _ResidualFunction(self.problem.with_values(values), names, self.weights)


@dataclass(frozen=True)
class _Settings:
    """Calibration settings after defaults from the config's ``calibration`` section."""

    loss: str
    multistart: int
    joint: bool
    rng: np.random.Generator


def _settings(config, loss, multistart, joint, rng, seed) -> _Settings:
    """Fill the keyword defaults from ``config.calibration`` and check them."""
    section = config.calibration or {}
    loss = loss or section.get("loss", "linear")
    if loss not in LOSS_NAMES:
        raise CalibrationError(f"loss must be one of {', '.join(LOSS_NAMES)}; got {loss!r}")
    multistart = int(multistart if multistart is not None else section.get("multistart", 8))
    if multistart < 1:
        raise CalibrationError(f"multistart must be >= 1, got {multistart}")
    joint = bool(section.get("joint", False) if joint is None else joint)
    if rng is None:
        rng = np.random.default_rng(seed if seed is not None else section.get("seed", 0))
    return _Settings(loss, multistart, joint, rng)


def _residuals_at(problem, values, stages, loss):
    """ln f and ln zeta residuals at ``values`` and their scatter, with the parameter counts."""
    fitted = problem.with_values(values)
    lf, lz = fitted.predict_log(fitted.parameters(np.zeros((1, 0)), []))
    rf, rz = lf[0] - problem.log_f_obs, lz[0] - problem.log_z_obs
    kf = len(stages["frequency"].names) if "frequency" in stages else 0
    kz = len(stages["damping"].names) if "damping" in stages else 0
    return rf, rz, kf, kz, _scatter(rf, kf, loss), _scatter(rz, kz, loss)


def _fit_stages(problem, free, free_map, settings, sig_f0, sig_z0):
    """Stage 1 (frequency), stage 2 (damping), and the optional joint refinement."""
    values = {f.name: f.initial for f in free}
    stages = {}
    for key, names, weights in (
            ("frequency", [f.name for f in free if f.name in FREQUENCY_PARAMETERS],
             (sig_f0, None)),
            ("damping", [f.name for f in free if f.name in DAMPING_PARAMETERS],
             (None, sig_z0))):
        if names:
            stages[key], values = _fit_identifiable(_Residuals(problem, *weights), names,
                                                    free_map, settings.loss, settings.rng,
                                                    settings.multistart, values)
    resid = _residuals_at(problem, values, stages, settings.loss)
    if settings.joint:
        active = [n for st in stages.values() for n in st.names]
        st, values = _fit_identifiable(_Residuals(problem, resid[4], resid[5]), active,
                                       free_map, settings.loss, settings.rng, 1, values)
        st.fixed = [n for s in stages.values() for n in s.fixed] + st.fixed
        stages["joint"] = st
        resid = _residuals_at(problem, values, stages, settings.loss)
    return stages, values, resid


def _parameter_covariance(stages, free, joint):
    """Names, log standard errors and correlation of the estimated parameters: the joint
    covariance, or the stages' blocks (stage 2 conditional on stage 1)."""
    corr_names, log_std = [], {f.name: math.nan for f in free}
    blocks = [stages["joint"]] if joint else list(stages.values())
    for st in blocks:
        corr_names += st.names
        for n, v in zip(st.names, np.sqrt(np.maximum(np.diag(st.cov_log), 0)), strict=True):
            log_std[n] = float(v)
    k = len(corr_names)
    cov = np.zeros((k, k))
    i = 0
    for st in blocks:
        c = st.cov_log
        cov[i:i + c.shape[0], i:i + c.shape[0]] = c
        i += c.shape[0]
    d = np.sqrt(np.diag(cov)) if k else np.zeros(0)
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation = cov / np.outer(d, d) if k else np.zeros((0, 0))
    return corr_names, log_std, correlation


def _notes(stages, free_map, identified, values, binned) -> list[str]:
    """Plain-language findings: unconstrained parameters, bounds reached, scatter by tension."""
    notes: list[str] = []
    for st in stages.values():
        for n in st.fixed:
            if n in identified and not identified[n]:
                std0 = st.first_round_log_std.get(n, math.nan)
                note = (f"{n} is not constrained by the data (log standard error "
                        f"{std0:.3g} > {UNIDENTIFIED_LOG_STD}); fixed at its initial value "
                        f"{free_map[n].initial:.6g}")
                if note not in notes:
                    notes.append(note)
    for n, v in values.items():
        f = free_map[n]
        if identified[n] and (math.isclose(v, f.lower, rel_tol=1e-6)
                              or math.isclose(v, f.upper, rel_tol=1e-6)):
            notes.append(f"{n} = {v:.6g} is at a bound [{f.lower:.3g}, {f.upper:.3g}]; widen "
                         "the bounds or check the data")
    for key, label in (("sigma_f", "frequency"), ("sigma_zeta", "damping")):
        vals = [b[key] for b in binned]
        if len(vals) >= 2 and max(vals) > 2 * min(vals):
            notes.append(f"the {label} scatter varies with tension "
                         f"({', '.join(f'{v:.3g}' for v in vals)} in the tension bins); the "
                         "config's discrepancy uses the overall value")
    return notes


def calibrate(config: BoltConfig, data: TrainingData, *, free=None, loss=None,
              multistart=None, joint=None, rng=None, seed=None) -> CalibrationResult:
    """Calibrate ``config`` on ``data`` by least squares (Eq. 22, then Eqs. 19 and 23).

    Parameters
    ----------
    config : BoltConfig
        Bolt type; its ``calibration`` section supplies defaults for every keyword.
    data : TrainingData
        Lowest-mode frequency (Hz) and damping ratio at known tensions (N).
    free : list of FreeParameter or sequence of str, optional
        Free coefficients (default: ``calibration.free_parameters`` or c1..c4, cbar_u,
        cbar_theta, d_e; all nondimensional, Eq. 6).
    loss : {"linear", "soft_l1", "huber", "cauchy"}, optional
        Least-squares loss (default ``calibration.loss`` or linear).
    multistart : int, optional
        Number of starts (default ``calibration.multistart`` or 8).
    joint : bool, optional
        Refine frequency and damping parameters jointly (default ``calibration.joint``
        or False).
    rng : numpy.random.Generator, optional
        For the multistart draws; default ``numpy.random.default_rng(seed)``.
    seed : int, optional
        Seed when ``rng`` is not given (default ``calibration.seed`` or 0).

    Returns
    -------
    CalibrationResult

    Raises
    ------
    CalibrationError
        Bad data, an unknown loss or free parameter, or a failed fit.
    """
    t_start = time.perf_counter()
    settings = _settings(config, loss, multistart, joint, rng, seed)
    if free is None or (len(free) and isinstance(free[0], str)):
        free = free_parameters(config, free)
    free_map = {f.name: f for f in free}
    problem = CalibrationProblem(config, data, free)
    stages, values, (rf, rz, kf, kz, sigma_f, sigma_z) = _fit_stages(
        problem, free, free_map, settings, config.discrepancy.frequency_rel_std,
        config.discrepancy.damping_log_std)
    corr_names, log_std, correlation = _parameter_covariance(stages, free, settings.joint)
    identified = {f.name: f.name in corr_names for f in free}
    binned = _binned(data.tension_N, rf, rz, kf, kz, settings.loss)
    notes = _notes(stages, free_map, identified, values, binned)
    calibrated = dataclasses.replace(
        config.replace_parameters(**values),
        discrepancy=Discrepancy(frequency_rel_std=sigma_f, damping_log_std=sigma_z))
    f_model = np.exp(rf + problem.log_f_obs)
    z_model = np.exp(rz + problem.log_z_obs)
    result = CalibrationResult(
        config=calibrated, initial_config=config, data=data, free=list(free),
        values=values, log_std=log_std, identified=identified, correlation=correlation,
        corr_names=corr_names, sigma_f=sigma_f, sigma_zeta=sigma_z,
        scatter_by_tension=binned,
        rmse_frequency_hz=float(np.sqrt(np.mean((f_model - data.frequency_hz) ** 2))),
        rmse_damping=float(np.sqrt(np.mean((z_model - data.damping_ratio) ** 2))),
        stages=stages, notes=notes,
        method="least squares" + (" (joint)" if settings.joint
                                  else " (frequency, then damping)"),
        loss=settings.loss, elapsed_s=time.perf_counter() - t_start, problem=problem,
        residual_log_f=rf, residual_log_zeta=rz)
    logger.info("least-squares calibration done in %.2f s", result.elapsed_s)
    return result
