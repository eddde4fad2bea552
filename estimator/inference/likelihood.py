"""The one likelihood of the tension, shared by the inversion and the tracker.

Observables
    ``z = (ln f_1, ..., ln f_m, ln zeta_1)``: the natural log of each used mode's identified
    frequency (Hz) and of mode 1's damping ratio. In log units a relative error is the same
    whether it is scaled by the model's or by the measured value, which removes the old
    difference between inversion (``f_model``) and tracking (``f_measured``).

Mean
    The bolt type's mean curves, ``ln f_k(N)`` and ``ln zeta_1(N)`` from the calibrated forward
    model (its tabulated surrogate).

Covariance (full, d x d, depends on N)
    - measurement: ``diag((frequency_std_hz / f)**2, (damping_ratio_std / zeta)**2)`` from the
      identification (delta method, log units);
    - with a ``population`` section in the config (interface 1): the between-bolt covariance
      of a NEW bolt of the type, plus the calibration's own uncertainty of the mean curve
      (``mean_cov``), plus the tap-to-tap repeatability ``diag(tap_std**2)``, all interpolated
      linearly in N. The cross-mode correlation (a bolt's common frequency scale) is in it.
    - without one: today's discrepancy (``bolt.model_uncertainty``: relative frequency std
      and ln-zeta std, with the calibration's predictive spread) on mode 1 only, independent.
    - a higher mode that the calibration does not cover joins only when forced
      (``force_higher_modes=True``) and then gets a wide, independent ln f std of
      :data:`FORCED_MODE_LOG_STD` on top of its discrepancy, flagged ``forced_mode``.

A NEW bolt of a type calibrated on few bolts (:func:`population_predictive`)
    ``Sigma_hat`` from n bolts is itself uncertain, so the spread of a bolt the calibration
    never saw is wider and heavier-tailed than ``Sigma_hat``: the predictive of a new draw
    from a normal whose covariance (and centre) were estimated from n draws is a Student-t
    with ``n - 1`` degrees of freedom and scale ``Sigma_hat (n + 1) / n`` (the multivariate
    t predictive of the normal-inverse-Wishart model, in its one-dimensional form; Gelman et
    al., *Bayesian Data Analysis*, Sec. 3.6). The between-bolt covariance is scaled by
    ``(n + 1) / n`` (the centre: the type's mean curves carry a common-scale offset that
    ``mean_cov`` does not hold), and the density's degrees of freedom become
    ``min(dof, n - 1)`` (at least :data:`MIN_POPULATION_DOF`), with ``c^2`` chosen so that
    a 1-D 90 % interval is the t_{n-1} predictive's. A population of one bolt (the
    documented default from tolerances, already conservative) or of many bolts (an oracle)
    is left as it is.

Density: multivariate Student-t with a leave-one-out mixture
    ``p(z | N) = (1 - eps) t_nu(z; mu, c^2 S) + eps/d sum_j t_nu(z_-j; mu_-j, c^2 S_-j) q_j(z_j)``
    with ``nu = 5`` (:data:`DEFAULT_DOF`). The t gives the whole vector heavy tails; the
    mixture lets any single observable be an outlier (``q_j``: a broad Gaussian of std
    :data:`OUTLIER_LOG_STD` about the model), so one observable cannot pin the tension against
    all the others. A frequency is a candidate only when another (not forced) frequency
    remains: the damping alone (or a forced mode) locates the tension so loosely that its
    component would only fatten the far tails (and the reported std) of every valid tap.
    ``c^2 = (q_0.95 / t_nu,0.95)**2`` makes the 1-D t's 90 % interval the
    predictive's: ``q = z`` (the Gaussian's; in a Gaussian world the intervals keep their
    coverage) for a population of many bolts or none, ``q = t_{n-1}`` for one estimated
    from n bolts. Marginals of the
    Gaussian part come from the precision matrix P = S^-1 (Schur complement):
    ``Q_-j = Q - (P e)_j**2 / P_jj``, ``ln det S_-j = ln det S + ln P_jj``.

Standardized residuals (model check)
    ``r_j = (P e)_j / sqrt(P_jj)``: observable j against what the others predict for it
    (its conditional residual under the full covariance), independent of the axis order.
"""

from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass

import numpy as np

from estimator.constants import N_PER_KN
from estimator.exceptions import InversionError
from estimator.validation import as_nonnegative, as_positive, as_positive_int

__all__ = [
    "ModalMeasurement",
    "TensionLikelihood",
    "ModelCheck",
    "as_measurements",
    "surrogate_of",
    "population_of",
    "higher_modes_validated",
    "higher_modes_join",
    "t_scale2",
    "population_predictive",
    "PopulationPredictive",
    "DEFAULT_DOF",
    "MIN_POPULATION_DOF",
    "DISCREPANCY_TAP_SHARE",
    "FORCED_MODE_LOG_STD",
    "OUTLIER_LOG_STD",
    "OUTLIER_WEIGHT",
    "CHECK_MAX_RESIDUAL",
    "CHECK_MIN_P_VALUE",
]

logger = logging.getLogger(__name__)

#: Without a population section, this share of the discrepancy variance is tap-to-tap and the
#: rest persists over a bolt's sequence (the tracker's offset state); the single-signal
#: likelihood uses their sum, the discrepancy itself.
DISCREPANCY_TAP_SHARE = 0.25
#: Degrees of freedom of the multivariate Student-t (heavy tails, finite variance).
DEFAULT_DOF = 5.0
#: Smallest degrees of freedom of a new bolt's predictive (two training bolts give t_1, whose
#: variance is infinite; t_2 keeps the reported std finite-ish while staying very wide).
MIN_POPULATION_DOF = 2.0
#: ln f std added to a forced higher mode the calibration does not cover: 5 %, larger than
#: the common-mode spread of a bolt type from E, rho, l and d tolerances (about 2-3 %).
FORCED_MODE_LOG_STD = 0.05
#: Std (log units) of the broad density of an observable treated as an outlier: a factor e.
OUTLIER_LOG_STD = 1.0
#: Prior probability that one of the observables is an outlier (split evenly over them).
OUTLIER_WEIGHT = 0.05
#: Model check: |standardized residual| above this is inconsistent.
CHECK_MAX_RESIDUAL = 4.0
#: Model check: posterior-predictive p-value below this is inconsistent.
CHECK_MIN_P_VALUE = 1e-3
_N_NODES = 129  # nodes of the tabulated covariance (smooth in N)
_N_MEAN_NODES = 4097  # nodes of the tabulated mean, in u = sqrt(N / N_high)
_INVALID_VAR = 1e8  # variance given to ln zeta where the model's zeta is not valid
_REACH_GRID = 2001


@dataclass(frozen=True, kw_only=True)
class ModalMeasurement:
    """One identified mode of a tap test.

    Parameters
    ----------
    frequency_hz : float
        Identified natural frequency, Hz.
    frequency_std_hz : float
        Standard deviation of the identified frequency, Hz (>= 0).
    damping_ratio : float, optional
        Identified modal damping ratio, dimensionless (> 0). ``None`` if not identified.
    damping_ratio_std : float, optional
        Standard deviation of the damping ratio, dimensionless (>= 0). ``None`` counts as 0.
    mode : int
        Bending-mode number, 1 for the lowest mode.
    snr_db : float, optional
        Signal-to-noise ratio of the identified mode, dB (for the quality warning).
    """

    frequency_hz: float
    frequency_std_hz: float
    damping_ratio: float | None = None
    damping_ratio_std: float | None = None
    mode: int = 1
    snr_db: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "frequency_hz",
                           as_positive(self.frequency_hz, "frequency_hz", error=InversionError))
        object.__setattr__(self, "frequency_std_hz", as_nonnegative(
            self.frequency_std_hz, "frequency_std_hz", error=InversionError))
        if self.damping_ratio is not None:
            object.__setattr__(self, "damping_ratio", as_positive(
                self.damping_ratio, "damping_ratio", error=InversionError))
        if self.damping_ratio_std is not None:
            object.__setattr__(self, "damping_ratio_std", as_nonnegative(
                self.damping_ratio_std, "damping_ratio_std", error=InversionError))
        object.__setattr__(self, "mode", as_positive_int(self.mode, "mode", error=InversionError))

    def to_dict(self) -> dict:
        """Plain-JSON dict of the measurement.

        Returns
        -------
        dict
            ``mode`` (int), ``frequency_hz`` and ``frequency_std_hz`` (Hz),
            ``damping_ratio`` and ``damping_ratio_std`` (dimensionless, ``None`` when not
            identified).
        """
        return {"mode": self.mode, "frequency_hz": self.frequency_hz,
                "frequency_std_hz": self.frequency_std_hz, "damping_ratio": self.damping_ratio,
                "damping_ratio_std": self.damping_ratio_std}


def as_measurements(measurements, name: str = "measurements", allow_empty: bool = False
                    ) -> tuple[ModalMeasurement, ...]:
    """Validate one ModalMeasurement or a sequence of them (distinct mode numbers).

    Parameters
    ----------
    measurements : ModalMeasurement or sequence of ModalMeasurement
        Identified modes (Hz, dimensionless damping).
    name : str
        Argument name used in error messages.
    allow_empty : bool
        Accept an empty sequence.

    Returns
    -------
    tuple of ModalMeasurement

    Raises
    ------
    InversionError
        Not measurements, empty (unless allowed) or a repeated mode number.
    """
    if isinstance(measurements, ModalMeasurement):
        measurements = (measurements,)
    try:
        items = tuple(measurements)
    except TypeError:
        raise InversionError(
            f"{name} must be a ModalMeasurement or a sequence of them, got "
            f"{type(measurements).__name__}") from None
    if not items and not allow_empty:
        raise InversionError(f"{name} must hold at least one ModalMeasurement")
    for item in items:
        if not isinstance(item, ModalMeasurement):
            raise InversionError(
                f"{name} must hold ModalMeasurement objects, got {type(item).__name__}")
    modes = [m.mode for m in items]
    if len(set(modes)) != len(modes):
        raise InversionError(f"{name} has a repeated mode number: {modes}")
    return items


def surrogate_of(bolt):
    """The bolt's surrogate and its tension range (N, N).

    Parameters
    ----------
    bolt : BoltModel
        Any object with ``surrogate()`` and ``tension_range_N``.

    Returns
    -------
    (surrogate, (low_N, high_N))

    Raises
    ------
    InversionError
        ``bolt`` is not a bolt model.
    """
    try:
        surrogate = bolt.surrogate()
        low, high = (float(v) for v in bolt.tension_range_N)
    except AttributeError:
        raise InversionError(
            "bolt must be a BoltModel (with .surrogate() and .tension_range_N), got "
            f"{type(bolt).__name__}") from None
    return surrogate, (low, high)


def population_of(bolt):
    """The bolt type's population (interface 1), or None.

    ``bolt.population`` (a :class:`~estimator.model.bolt.BoltModel` returns its config's
    section, or a population it was built with), else ``bolt.config.population``.

    Parameters
    ----------
    bolt : BoltModel or object
        Anything with a ``population`` attribute or a ``config.population``.

    Returns
    -------
    population or None
        The population section (interface 1), or None when the bolt has none.
    """
    pop = getattr(bolt, "population", None)
    if pop is None:
        pop = getattr(getattr(bolt, "config", None), "population", None)
    return pop


def higher_modes_validated(bolt, tension_N: float) -> bool:
    """Whether the calibration validated its higher modes at ``tension_N``.

    False below the population's ``higher_modes_from_kN``: the tension the calibration's
    leave-bolts-out cross-validation found the all-mode estimate less honest than mode 1's
    below (:mod:`calibration.cross_validation`). True without a population or without
    that field.

    Parameters
    ----------
    bolt : BoltModel or object
        The bolt type (see :func:`population_of`).
    tension_N : float
        Tension, N (the signal pipeline passes the lower end of the mode-1 posterior's 90 %
        interval: :func:`higher_modes_join`).

    Returns
    -------
    bool
    """
    pop = population_of(bolt)
    gate = getattr(pop, "higher_modes_from_kN", None)
    return gate is None or float(tension_N) >= gate * N_PER_KN


def higher_modes_join(bolt, mode1_posterior) -> bool:
    """Whether the higher modes join a tap's inversion by default: when the mode-1
    posterior's 90 % interval lies at or above the calibration's ``higher_modes_from_kN``
    (:func:`higher_modes_validated` at its lower end), so that the tension is in the
    validated range with at least 95 % mode-1 probability.

    Why the lower end and not the median: at the shipped M12x260's first tightening step
    (about 1.3 kN, just above its 1.18 kN gate) half the taps' mode-1 medians passed the gate
    and their modes 1-3 intervals held 63 % of the truths; with the lower end the step is
    covered 90-100 % (mode 1 alone: 90-100 %), at the same RMSE over all steps
    (docs/population.md, "Session 8").

    Parameters
    ----------
    bolt : BoltModel or object
        The bolt type (see :func:`population_of`).
    mode1_posterior : object
        The tap's mode-1 posterior, with ``ci90_N`` (N).

    Returns
    -------
    bool
    """
    return higher_modes_validated(bolt, float(mode1_posterior.ci90_N[0]))


@functools.lru_cache(maxsize=8)
def t_scale2(dof: float) -> float:
    """Scale factor c^2 of the Student-t so that its 90 % interval is the Gaussian's.

    Parameters
    ----------
    dof : float
        Degrees of freedom (> 2).

    Returns
    -------
    float
        ``(z_0.95 / t_dof,0.95)**2``, dimensionless.
    """
    from scipy import stats

    return float((stats.norm.ppf(0.95) / stats.t.ppf(0.95, dof)) ** 2)


@dataclass(frozen=True)
class PopulationPredictive:
    """How the spread of a NEW bolt follows from a population estimated on few bolts.

    Attributes
    ----------
    dof : float
        Degrees of freedom of the predictive Student-t (``inf``: Gaussian, the covariance
        taken as known).
    between_scale : float
        Factor on the between-bolt covariance (dimensionless, >= 1).
    reason : str
        One line: why.
    """

    dof: float
    between_scale: float
    reason: str


def population_predictive(population) -> PopulationPredictive:
    """Predictive of a new bolt given a population fitted on ``population.n_bolts`` bolts.

    With n >= 2 fitted bolts: Student-t with ``max(n - 1, MIN_POPULATION_DOF)`` dof and the
    between-bolt covariance times ``(n + 1) / n`` (module doc). A one-bolt population (its
    ``default_between_bolt`` is the conservative default from tolerances) and a population
    without ``n_bolts`` are taken as they are (dof ``inf``, scale 1).

    Parameters
    ----------
    population : Population or None
        Interface 1 (``n_bolts``, ``default_between_bolt``).

    Returns
    -------
    PopulationPredictive
    """
    if population is None:
        return PopulationPredictive(math.inf, 1.0, "no population")
    n = getattr(population, "n_bolts", None)
    if getattr(population, "default_between_bolt", False) or n is None or int(n) < 2:
        return PopulationPredictive(math.inf, 1.0, "between-bolt default, taken as known")
    n = int(n)
    return PopulationPredictive(
        max(float(n - 1), MIN_POPULATION_DOF), (n + 1) / n,
        f"between-bolt covariance estimated from {n} bolts: Student-t({n - 1}) predictive, "
        f"scale x {(n + 1) / n:.3g}")


@functools.lru_cache(maxsize=32)
def _t_quantile95(dof: float) -> float:
    """The 95 % point of Student-t(dof); the normal's for infinite dof."""
    from scipy import stats

    return float(stats.norm.ppf(0.95) if math.isinf(dof) else stats.t.ppf(0.95, dof))


def _parse_axis(name: str) -> tuple[str, int]:
    """('f' | 'zeta', mode) of a population observable name such as ``ln_f2``."""
    text = str(name).strip()
    for kind, prefix in (("zeta", "ln_zeta"), ("f", "ln_f")):
        if text.startswith(prefix) and text[len(prefix):].isdigit():
            return kind, int(text[len(prefix):])
    raise InversionError(f"population.observables: unknown observable {name!r} "
                         "(expected ln_f<k> or ln_zeta1)")


def _interp_matrices(t_nodes, table, tension_N):
    """Elementwise linear interpolation of (n_nodes, d, d) matrices at ``tension_N``."""
    n_nodes, d, _ = table.shape
    flat = table.reshape(n_nodes, d * d)
    out = np.empty((np.size(tension_N), d * d))
    for j in range(d * d):
        out[:, j] = np.interp(tension_N, t_nodes, flat[:, j])
    out = out.reshape(-1, d, d)
    return 0.5 * (out + np.swapaxes(out, 1, 2))


def _t_logpdf(q, logdet, dim, dof):
    """Log density of a dim-variate Student-t at Mahalanobis q with scale log-determinant."""
    if np.ndim(dim):
        from scipy.special import gammaln

        dim = np.asarray(dim, dtype=float)
        lg = gammaln(0.5 * (dof + dim))
    else:
        lg = math.lgamma(0.5 * (dof + dim))
    return (lg - math.lgamma(0.5 * dof)
            - 0.5 * dim * math.log(dof * math.pi) - 0.5 * logdet
            - 0.5 * (dof + dim) * np.log1p(q / dof))


@dataclass(frozen=True)
class ModelCheck:
    """Does one signal fit the model anywhere in the tension range? (interface 4)

    Attributes
    ----------
    status : str
        ``"ok"`` or ``"inconsistent"``.
    p_value : float
        Posterior-predictive p-value of the Mahalanobis distance (dimensionless).
    residuals : dict
        Standardized residual of each observable at the posterior median
        (``frequency_1``, ..., ``damping_ratio``), dimensionless.
    message : str
        Which observable does not fit, and why ("" when ok).
    """

    status: str
    p_value: float
    residuals: dict
    message: str = ""

    def to_dict(self) -> dict:
        """The JSON ``model_check`` object.

        Returns
        -------
        dict
            ``status`` (``"ok"`` or ``"inconsistent"``), ``p_value`` (dimensionless),
            ``residuals`` (standardized residual by observable name, dimensionless) and
            ``message`` (str, "" when ok).
        """
        return {"status": self.status, "p_value": float(self.p_value),
                "residuals": {k: float(v) for k, v in self.residuals.items()},
                "message": self.message}


class TensionLikelihood:
    """Vectorised likelihood of the tension for one set of measured modes.

    Parameters
    ----------
    bolt : BoltModel
        The forward model (surrogate, ``model_uncertainty``, ``tension_range_N``; its
        population when it has one).
    measurements : ModalMeasurement or sequence of ModalMeasurement
        Identified modes (Hz, dimensionless damping).
    use_damping : bool
        Use ln zeta of mode 1 when it was identified.
    force_higher_modes : bool
        Let higher modes the calibration does not cover join, with wide marked uncertainty.
    dof : float
        Student-t degrees of freedom (> 2); a population estimated from few bolts lowers
        the density's dof to its predictive's (:func:`population_predictive`).
    population : object, optional
        Override the bolt's population (attributes of interface 1).

    Attributes
    ----------
    names : tuple of str
        Observables used, ``frequency_<k>`` and ``damping_ratio``.
    z : numpy.ndarray
        Measured observables (log units).
    flags : list of (str, str)
        Codes and messages about the choice of observables.
    predictive : PopulationPredictive
        The new-bolt predictive of the population (dof, between-bolt scale).
    dof, c2 : float
        The density's degrees of freedom and scale factor (module doc).
    mean_table, u_nodes, u_scale
        The tabulated mean curves behind :meth:`mean` (read-only properties).
    """

    def __init__(self, bolt, measurements, *, use_damping=True, force_higher_modes=False,
                 dof=DEFAULT_DOF, population=None):
        self.bolt = bolt
        self.measurements_all = as_measurements(measurements)
        self.surrogate, self.tension_range_N = surrogate_of(bolt)
        low, high = self.tension_range_N
        if not high > low:
            raise InversionError(f"bolt.tension_range_N must be increasing, got {(low, high)}")
        dof = float(as_positive(dof, "dof", error=InversionError))
        if dof <= 2:
            raise InversionError(f"dof must be > 2, got {dof}")
        self.population = population_of(bolt) if population is None else population
        # A population from few bolts: its new bolt is a heavier-tailed, wider t (module doc).
        self.predictive = population_predictive(self.population)
        self.dof = min(dof, self.predictive.dof)
        self.c2 = (t_scale2(self.dof) if math.isinf(self.predictive.dof) else
                   (_t_quantile95(self.predictive.dof) / _t_quantile95(self.dof)) ** 2)
        self.flags: list[tuple[str, str]] = []
        self.choose_axes(bool(use_damping), bool(force_higher_modes))
        self._tabulate_mean()
        self._tabulate_covariance()

    @classmethod
    def observables_like(cls, template: TensionLikelihood, measurements, *,
                         use_damping=True, force_higher_modes=False) -> TensionLikelihood:
        """The observables of other measurements of the same bolt set-up, without tables.

        The bolt, surrogate, tension range, population, predictive, ``dof`` and ``c2`` are
        ``template``'s (not copied); :meth:`choose_axes` then picks the observables of
        ``measurements``. The mean and covariance tables are not built (building them is
        most of the constructor's cost), so :meth:`mean`, :meth:`covariance`,
        :meth:`log_likelihood` and everything that evaluates the density are unavailable;
        use the template's tables over its axes instead.

        Parameters
        ----------
        template : TensionLikelihood
            A fully built likelihood of the same bolt and options.
        measurements : ModalMeasurement or sequence of ModalMeasurement
            Identified modes (Hz, dimensionless damping).
        use_damping : bool
            Use ln zeta of mode 1 when it was identified.
        force_higher_modes : bool
            Let higher modes the calibration does not cover join (wide marked uncertainty).

        Returns
        -------
        TensionLikelihood
            With ``names``, ``axes``, ``z`` (log units), ``meas_var`` (log units squared),
            ``measurements``, ``pop_index`` and ``flags`` set.

        Raises
        ------
        InversionError
            The measurements are invalid, or no mode is covered by the model and
            calibration.
        """
        lik = object.__new__(cls)
        for name in ("bolt", "surrogate", "tension_range_N", "population", "predictive",
                     "dof", "c2"):
            setattr(lik, name, getattr(template, name))
        lik.measurements_all = as_measurements(measurements)
        lik.flags = []
        lik.choose_axes(use_damping, force_higher_modes)
        return lik

    # ------------------------------------------------------------------ set-up
    def _flag(self, code, message):
        """Record one (code, message) flag about the choice of observables."""
        self.flags.append((code, message))

    def choose_axes(self, use_damping, force_higher_modes):
        """Pick the observables: calibrated modes, forced modes, mode-1 damping.

        Sets ``measurements`` (the modes used), ``axes`` ((kind, mode, source) with kind
        ``"f"`` or ``"zeta"`` and source ``"pop"``, ``"disc"`` or ``"forced"``), ``names``,
        ``z`` (log units), ``meas_var`` (the identification variances, delta method, log
        units squared), ``rows``, ``has_damping`` and ``pop_index``, and appends to
        ``flags`` (``mode_ignored``, ``forced_mode``, ``mode_not_calibrated``). Reads
        ``measurements_all``, ``surrogate``, ``tension_range_N`` and ``population``.

        Parameters
        ----------
        use_damping : bool
            Use ln zeta of mode 1 when it was identified.
        force_higher_modes : bool
            Let higher modes the calibration does not cover join (source ``"forced"``).

        Raises
        ------
        InversionError
            No measured mode is covered by the bolt model or, without forcing, by the
            calibration.
        """
        force = force_higher_modes
        probe_f, _ = self.surrogate.evaluate(np.array(self.tension_range_N))
        n_model = int(np.shape(probe_f)[0])
        pop = self.population
        pop_axes = [_parse_axis(a) for a in pop.observables] if pop is not None else []
        covered = {k for kind, k in pop_axes if kind == "f"} if pop is not None else {1}
        axes, used = [], []  # axes: (kind, mode, source) with source "pop" | "disc" | "forced"
        for m in sorted(self.measurements_all, key=lambda m: m.mode):
            if m.mode > n_model:
                self._flag("mode_ignored",
                           f"mode {m.mode} (f = {m.frequency_hz:.2f} Hz) is not covered by the "
                           f"bolt model ({n_model} modes) and was ignored")
                continue
            if m.mode in covered:
                axes.append(("f", m.mode, "pop" if pop is not None else "disc"))
            elif force:
                axes.append(("f", m.mode, "forced"))
                self._flag("forced_mode",
                           f"mode {m.mode} is not covered by the calibration and was forced in "
                           f"with a wide {100 * FORCED_MODE_LOG_STD:.0f} % frequency "
                           "uncertainty; its weight in the estimate is small")
            else:
                self._flag("mode_not_calibrated",
                           f"mode {m.mode} (f = {m.frequency_hz:.2f} Hz) was identified but the "
                           "calibration does not cover it; it was left out (use "
                           "force_higher_modes to add it with wide uncertainty)")
                continue
            used.append(m)
        if not used:
            raise InversionError(
                f"measurements: no mode is covered by the bolt model ({n_model} modes)"
                if all(m.mode > n_model for m in self.measurements_all) else
                "measurements: no identified mode is covered by the calibration")
        first = next((m for m in used if m.mode == 1), None)
        if use_damping and first is not None and first.damping_ratio is not None:
            src = "pop" if pop is not None and ("zeta", 1) in pop_axes else "disc"
            axes.append(("zeta", 1, src))
        self.measurements = tuple(used)
        self.axes = tuple(axes)
        self.names = tuple(f"frequency_{k}" if kind == "f" else "damping_ratio"
                           for kind, k, _ in axes)
        by_mode = {m.mode: m for m in used}
        z, var = [], []
        for kind, k, _ in axes:
            m = by_mode[k]
            if kind == "f":
                z.append(math.log(m.frequency_hz))
                var.append((m.frequency_std_hz / m.frequency_hz) ** 2)
            else:
                z.append(math.log(m.damping_ratio))
                var.append(((m.damping_ratio_std or 0.0) / m.damping_ratio) ** 2)
        self.z = np.array(z)
        self.meas_var = np.array(var)
        self.rows = np.array([k - 1 for kind, k, _ in axes if kind == "f"])
        self.has_damping = any(kind == "zeta" for kind, _, _ in axes)
        self.pop_index = [pop_axes.index((kind, k)) if src == "pop" else -1
                          for kind, k, src in axes]

    def _tabulate_covariance(self):
        """Model covariance at nodes over the range, split into the part that persists over
        a bolt's sequence (between-bolt + mean curve) and the tap-to-tap part."""
        low, high = self.tension_range_N
        nodes = np.linspace(low, high, _N_NODES)
        d = len(self.axes)
        persistent = np.zeros((nodes.size, d, d))
        tap = np.zeros(d)
        pop = self.population
        ip = [i for i, j in enumerate(self.pop_index) if j >= 0]
        if ip:
            jp = [self.pop_index[i] for i in ip]
            t_pop = np.asarray(pop.tension_kN, dtype=float) * N_PER_KN
            between = (self.predictive.between_scale
                       * np.asarray(pop.between_bolt_cov, dtype=float)[:, jp][:, :, jp])
            mean = np.asarray(pop.mean_cov, dtype=float)[:, jp][:, :, jp]
            block = _interp_matrices(t_pop, between + mean, nodes)
            persistent[np.ix_(np.arange(nodes.size), ip, ip)] = block
            tap[ip] = np.asarray(pop.tap_std, dtype=float)[jp] ** 2
        for i, (kind, k, src) in enumerate(self.axes):
            if src == "pop":
                continue
            rel, lnstd = (np.broadcast_to(np.asarray(v, dtype=float), nodes.shape)
                          for v in self.bolt.model_uncertainty(nodes, mode=k))
            # ln(1 + rel) ~ rel: the relative std is the std of ln f.
            var = lnstd ** 2 if kind == "zeta" else rel ** 2
            # Without a population the split of the discrepancy between bolt (persistent)
            # and tap is unknown: DISCREPANCY_TAP_SHARE of it counts as tap-to-tap.
            tap[i] = DISCREPANCY_TAP_SHARE * float(np.min(var))
            persistent[:, i, i] = var - tap[i]
            if src == "forced":
                persistent[:, i, i] += FORCED_MODE_LOG_STD ** 2
        self.nodes_N = nodes
        self.persistent_table = persistent
        self.tap_var = tap
        table = persistent + np.diag(tap)[None]
        self.model_cov_table = table
        total = table + np.diag(self.meas_var)[None]
        self.precision_table = np.linalg.inv(total)
        self.logdet_table = np.linalg.slogdet(total)[1]
        self.sdiag_table = np.einsum("nii->ni", total)

    def persistent_covariance(self, tension_N) -> np.ndarray:
        """The part of the model covariance that persists over one bolt's sequence
        (between-bolt + mean curve), interpolated linearly in N from the nodes.

        Parameters
        ----------
        tension_N : array_like
            Tensions, N (n values; inside the range).

        Returns
        -------
        numpy.ndarray, shape (n, d, d)
            Covariance of the observables ``names``, log units squared.
        """
        t = np.atleast_1d(np.asarray(tension_N, dtype=float))
        return _interp_matrices(self.nodes_N, self.persistent_table, t)

    # ------------------------------------------------------------------ evaluation
    @property
    def mean_table(self) -> np.ndarray:
        """Tabulated model observables behind :meth:`mean`, shape (d, n_u), log units (ln Hz,
        ln of the dimensionless damping ratio; NaN where the model's zeta is invalid), at
        :attr:`u_nodes`. A read-only view."""
        view = self._mean_table.view()
        view.flags.writeable = False
        return view

    @property
    def u_nodes(self) -> np.ndarray:
        """Increasing nodes of :attr:`mean_table` in ``u = sqrt(N / u_scale)``, dimensionless,
        shape (n_u,). A read-only view."""
        view = self._u_nodes.view()
        view.flags.writeable = False
        return view

    @property
    def u_scale(self) -> float:
        """Tension that scales the table's coordinate ``u = sqrt(N / u_scale)``, N (the top of
        the tension range)."""
        return self._u_scale

    def _tabulate_mean(self):
        """Dense table of the model observables in u = sqrt(N / N_high) (speed)."""
        low, high = self.tension_range_N
        self._u_scale = high
        u0 = math.sqrt(max(low, 0.0) / high)
        u = np.linspace(u0, 1.0, _N_MEAN_NODES)
        # ln f of a rigid-like mode goes like ln u near N = 0: geometric nodes there.
        u = np.unique(np.concatenate([u, np.geomspace(max(u0, 1e-5), 0.5, 3000)]))
        self._u_nodes = u
        self._mean_table = self._mean_direct(u * u * high)

    def _mean_direct(self, tension_N) -> np.ndarray:
        """Model observables from the surrogate, shape (d, n); NaN where zeta is invalid."""
        f, zeta = self.surrogate.evaluate(np.atleast_1d(np.asarray(tension_N, dtype=float)))
        with np.errstate(invalid="ignore", divide="ignore"):
            rows = [np.log(np.asarray(f, dtype=float)[self.rows])]
            if self.has_damping:
                zz = np.asarray(zeta, dtype=float)[0]
                rows.append(np.where(np.isfinite(zz) & (zz > 0),
                                     np.log(np.where(zz > 0, zz, 1.0)), np.nan)[None])
        return np.concatenate(rows, axis=0)

    def mean(self, tension_N) -> np.ndarray:
        """Model observables (the type's mean curves) at given tensions.

        Linear interpolation of a table in u = sqrt(N / N_high) (uniform nodes plus
        geometric ones near N = 0, where ln f ~ ln u): :attr:`mean_table` at
        :attr:`u_nodes`.

        Parameters
        ----------
        tension_N : array_like
            Tensions, N (n values; inside the range, the table's end values outside it).

        Returns
        -------
        numpy.ndarray, shape (d, n)
            ln f (f in Hz) and ln zeta (zeta dimensionless) of the observables ``names``;
            NaN where the model's zeta is invalid.
        """
        t = np.atleast_1d(np.asarray(tension_N, dtype=float))
        u = np.sqrt(np.clip(t, 0.0, None) / self._u_scale)
        return np.stack([np.interp(u, self._u_nodes, row) for row in self._mean_table])

    def model_covariance(self, tension_N) -> np.ndarray:
        """Population (or discrepancy) covariance, without the measurement's.

        Parameters
        ----------
        tension_N : array_like
            Tensions, N (n values; inside the range).

        Returns
        -------
        numpy.ndarray, shape (n, d, d)
            Persistent plus tap-to-tap covariance of the observables, log units squared.
        """
        t = np.atleast_1d(np.asarray(tension_N, dtype=float))
        return _interp_matrices(self.nodes_N, self.model_cov_table, t)

    def covariance(self, tension_N) -> np.ndarray:
        """Full covariance S(N) of the observables (model + measurement).

        Parameters
        ----------
        tension_N : array_like
            Tensions, N (n values; inside the range).

        Returns
        -------
        numpy.ndarray, shape (n, d, d)
            :meth:`model_covariance` plus the identification variances ``meas_var`` on the
            diagonal, log units squared.
        """
        return self.model_covariance(tension_N) + np.diag(self.meas_var)[None]

    def _gaussian_parts(self, tension_N):
        """Residual e, S diagonal, precision P, Pe, Q, ln det S and the invalid mask at each
        tension. P and ln det S are interpolated from the nodes (S is smooth in N); an
        observable whose model value is invalid (zeta <= 0) is marginalised out exactly
        (Schur complement), which is what leaving its term out means under a full S."""
        t = np.atleast_1d(np.asarray(tension_N, dtype=float))
        mu = self.mean(t)
        e = (self.z[:, None] - mu).T  # (n, d)
        prec = _interp_matrices(self.nodes_N, self.precision_table, t)
        logdet = np.interp(t, self.nodes_N, self.logdet_table)
        sdiag = np.stack([np.interp(t, self.nodes_N, col) for col in self.sdiag_table.T], axis=1)
        bad = ~np.isfinite(e)
        e = np.where(bad, 0.0, e)
        pe = np.einsum("nij,nj->ni", prec, e)
        q = np.einsum("ni,ni->n", e, pe)
        if np.any(bad):
            for j in np.flatnonzero(np.any(bad, axis=0)):
                rows = bad[:, j]
                pjj = prec[rows, j, j]
                q[rows] -= pe[rows, j] ** 2 / pjj
                logdet[rows] += np.log(pjj)
        return e, sdiag, prec, pe, np.maximum(q, 0.0), logdet, bad

    def log_likelihood(self, tension_N) -> np.ndarray:
        """Log likelihood at ``tension_N`` (N, inside the range), shape (n,).

        Parameters
        ----------
        tension_N : array_like
            Tensions, N.

        Returns
        -------
        numpy.ndarray
            ln p(z | N) (Student-t with the leave-one-out mixture, see the module doc).
        """
        e, sdiag, prec, pe, q, logdet, bad = self._gaussian_parts(tension_N)
        d = e.shape[1]
        c2, nu = self.c2, self.dof
        # An axis already marginalised out (invalid zeta) counts as absent in the dimension.
        dim = d - np.sum(bad, axis=1) if np.any(bad) else d
        main = _t_logpdf(q / c2, logdet + dim * math.log(c2), dim, nu)
        if d < 2 or OUTLIER_WEIGHT <= 0:
            return main
        comps = [math.log1p(-OUTLIER_WEIGHT) + main]
        pdiag = np.einsum("nii->ni", prec)
        sharp = [j for j, (kind, _, src) in enumerate(self.axes)
                 if kind == "f" and src != "forced"]
        candidates = [j for j, (kind, _, _) in enumerate(self.axes)
                      if kind != "f" or any(i != j for i in sharp)]
        for j in candidates:
            qj = np.maximum(q - pe[:, j] ** 2 / pdiag[:, j], 0.0)
            ldj = logdet + np.log(pdiag[:, j])
            var_out = sdiag[:, j] + OUTLIER_LOG_STD ** 2
            outlier = -0.5 * (e[:, j] ** 2 / var_out + np.log(2 * math.pi * var_out))
            comp = (math.log(OUTLIER_WEIGHT / len(candidates))
                    + _t_logpdf(qj / c2, ldj + (dim - 1) * math.log(c2), dim - 1, nu)
                    + outlier)
            # An axis already without information (invalid zeta) is not an outlier candidate.
            comps.append(np.where(bad[:, j], -np.inf, comp))
        return np.logaddexp.reduce(np.stack(comps), axis=0)

    def standardized_residuals(self, tension_N: float) -> dict:
        """Standardized residual ``r_j = (P e)_j / sqrt(P_jj)`` of each observable at one
        tension (module doc).

        Parameters
        ----------
        tension_N : float
            Tension, N (inside the range).

        Returns
        -------
        dict
            Residual by observable name (``frequency_<k>``, ``damping_ratio``),
            dimensionless; NaN where the model's zeta is invalid.
        """
        e, sdiag, prec, pe, q, logdet, bad = self._gaussian_parts(np.array([float(tension_N)]))
        r = pe[0] / np.sqrt(np.diag(prec[0]))
        r = np.where(bad[0], np.nan, r)
        return dict(zip(self.names, r.tolist(), strict=True))

    def mahalanobis(self, tension_N) -> np.ndarray:
        """Squared Mahalanobis distance ``Q(N) = e^T S^-1 e`` of the observables under S(N)
        (an observable with an invalid model zeta marginalised out).

        Parameters
        ----------
        tension_N : array_like
            Tensions, N (n values; inside the range).

        Returns
        -------
        numpy.ndarray, shape (n,)
            Q at each tension, dimensionless (>= 0).
        """
        return self._gaussian_parts(tension_N)[4]

    def reach(self) -> list[dict]:
        """Observables outside what the model reaches over the range.

        Returns
        -------
        list of dict
            One per observable outside ``[min, max]`` of its mean curve: ``name``, ``mode``,
            ``side`` ("below"/"above"), ``n_sigma`` (distance to the nearest reachable value
            in marginal stds at that tension), ``low``/``high`` (the reachable interval, in
            the observable's own unit: Hz or dimensionless damping).
        """
        low, high = self.tension_range_N
        n = np.linspace(low, high, _REACH_GRID)
        mu = self.mean(n)
        cov = self.covariance(n)
        out = []
        for j, (kind, k, _) in enumerate(self.axes):
            ok = np.isfinite(mu[j])
            if not np.any(ok):
                continue
            mj = np.where(ok, mu[j], np.nan)
            i_lo, i_hi = int(np.nanargmin(mj)), int(np.nanargmax(mj))
            zj = self.z[j]
            if mj[i_lo] <= zj <= mj[i_hi]:
                continue
            edge = i_lo if zj < mj[i_lo] else i_hi
            sigma = math.sqrt(cov[edge, j, j])
            out.append({"name": self.names[j], "kind": kind, "mode": k,
                        "side": "below" if zj < mj[i_lo] else "above",
                        "n_sigma": abs(zj - mj[edge]) / sigma if sigma > 0 else math.inf,
                        "low": math.exp(mj[i_lo]), "high": math.exp(mj[i_hi]),
                        "value": math.exp(zj)})
        return out

    def model_check(self, median_N: float, samples_N) -> ModelCheck:
        """Model check of this signal at its posterior (interface 4).

        Parameters
        ----------
        median_N : float
            Posterior median tension, N (where the residuals are evaluated).
        samples_N : array_like
            Posterior samples of the tension, N (for the posterior-predictive p-value).

        Returns
        -------
        ModelCheck
            ``inconsistent`` when any |r| > :data:`CHECK_MAX_RESIDUAL`, p <
            :data:`CHECK_MIN_P_VALUE`, or an observable lies more than
            :data:`CHECK_MAX_RESIDUAL` marginal stds outside the model's reach.
        """
        from scipy import stats

        res = self.standardized_residuals(median_N)
        s = np.asarray(samples_N, dtype=float).ravel()
        if s.size > 400:
            s = np.quantile(s, (np.arange(400) + 0.5) / 400)
        low, high = self.tension_range_N
        s = np.clip(s, low, high)
        d = len(self.axes)
        q = self.mahalanobis(s)
        # Under the likelihood's t (scale c^2 S): (Q / c^2) / d ~ F(d, nu).
        p_value = float(np.mean(stats.f.sf(q / self.c2 / d, d, self.dof)))
        problems = []
        for name, r in res.items():
            if math.isfinite(r) and abs(r) > CHECK_MAX_RESIDUAL:
                problems.append(f"{name} does not fit (standardized residual {r:+.1f})")
        for item in self.reach():
            if item["n_sigma"] > CHECK_MAX_RESIDUAL:
                unit = "Hz" if item["kind"] == "f" else ""
                problems.append(
                    f"{item['name']} = {item['value']:.4g} {unit} is {item['n_sigma']:.1f} sigma "
                    f"{item['side']} what the model reaches over the range "
                    f"[{item['low']:.4g}, {item['high']:.4g}] {unit}".replace(" ]", "]"))
        if p_value < CHECK_MIN_P_VALUE:
            problems.append(f"posterior-predictive p-value {p_value:.1e} < {CHECK_MIN_P_VALUE:g}")
        if problems:
            message = "model check: " + "; ".join(dict.fromkeys(problems))
            return ModelCheck("inconsistent", p_value, res, message)
        return ModelCheck("ok", p_value, res, "")
