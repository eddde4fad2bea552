"""Table 1 of paper Section 5: the Eq. (29)/(30) coefficients per chain count, and k sweeps.

:func:`analyse_chain` simulates Eq. (24) for one chain count
(:mod:`estimator.contact.simulation`) and reduces it by Eqs. (27)-(30)
(:mod:`estimator.contact.reduction`); :func:`chain_table` does so for 1-4 chains with the
captions' preloads and impulses (Table 1 and its Eq. (30) companion), optionally beside a
linearised control run; :func:`coupling_sweep` repeats the table over the coupling stiffness
k, which the paper does not give.

Table 1's digits depend on the unknown k and on how the paper normalised F_cor and x
(docs/assumptions.md#normalisation): raw coefficients are SI, the ``*_norm`` ones are
``k1/k_c``, ``k2 A/k_c`` and ``k3 A²/k_c`` (A = peak envelope of the band-limited
displacement). The measured tables and what they show are in ``docs/section5.md``, written
by ``scripts/make_section5_docs.py``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from estimator.contact.model import (
    MASSES_PER_CHAIN,
    ChainParameters,
    as_mass_index,
    linear_modes,
)
from estimator.contact.reduction import (
    DEFAULT_EDGE_FRACTION,
    DEFAULT_FIT_METHOD,
    DEFAULT_SKIP_PERIODS,
    DEFAULT_TAPER_FRACTION,
    as_fit_method,
    correction_force,
    fit_correction_force,
)
from estimator.contact.simulation import (
    DEFAULT_ATOL,
    DEFAULT_DURATION_S,
    DEFAULT_IMPACT_MASS,
    DEFAULT_RTOL,
    DEFAULT_SAMPLE_INTERVAL_S,
    ChainResponse,
    ChainRun,
    response_spectrum,
    simulate_chains,
)
from estimator.exceptions import ModelError
from estimator.validation import as_nonnegative, as_positive_int

logger = logging.getLogger(__name__)

__all__ = [
    "PAPER_TABLE_1",
    "REPORTED_DIGITS",
    "REPORTED_K2_DIGITS",
    "SWEEP_COUPLINGS_N_PER_M",
    "ChainFit",
    "ChainTable",
    "CouplingSweep",
    "analyse_response",
    "analyse_chain",
    "analyse_chains",
    "chain_table",
    "chain_tables",
    "coupling_sweep",
]

#: Table 1 of the paper: chain count -> (|k1|, |k3|), normalisation not given.
PAPER_TABLE_1 = {1: (0.0649, 0.0158), 2: (0.0541, 0.0034), 3: (0.0508, 0.0010),
                 4: (0.0460, 0.0005)}
#: Significant digits printed/compared for the fitted coefficients: halving the integrator
#: tolerances or the output sampling interval changes none of them (tested).
REPORTED_DIGITS = 3
#: Significant digits of the near-zero k2 of the plain Eq. (30) fit (the consistent fit
#: reports NaN): its third digit moves when the sampling interval is halved (tested).
REPORTED_K2_DIGITS = 1
#: Couplings (N/m) of the documented sweep (docs/section5.md, ``bolt-model chains --sweep``).
SWEEP_COUPLINGS_N_PER_M = (1000.0, 1500.0, 2000.0, 2250.0, 2500.0, 2750.0, 3000.0, 3500.0,
                           4000.0, 5000.0, 6000.0, 7000.0, 10000.0)


def _json_float(value: float) -> float | None:
    """``value`` as a float, or None (JSON null) when it is NaN."""
    return None if math.isnan(value) else float(value)


def _normalised(name: str, power: int, doc: str) -> property:
    """Property: coefficient ``name`` of x^power made dimensionless by ``A^(power-1)/k_c``."""
    return property(lambda fit: getattr(fit, name) * fit._scale(power), doc=doc)


@dataclass(frozen=True)
class ChainFit:
    """Eq. (29) and Eq. (30) fits of F_cor(x) for one chain count.

    Raw coefficients are SI: ``k1`` (N/m), ``k2`` (N/m²), ``k3`` (N/m³). The ``*_norm``
    properties are the dimensionless fit of ``F_cor/(k_c A)`` against ``x/A``:
    ``k1/k_c``, ``k2 A/k_c``, ``k3 A²/k_c`` with ``A = amplitude_m`` (peak envelope of the
    band-limited displacement, m). ``first_mode_rad_s``, ``band_rad_s`` and
    ``highest_mode_rad_s`` are in rad/s; ``observed_mass``/``impact_mass`` are 0-based
    indices; ``linearised`` marks a fit of the linearised control system; ``fit_method`` is
    "consistent" or "plain" (:func:`~estimator.contact.reduction.fit_correction_force`),
    ``damping_correction_N_s_per_m`` the c_cor of the consistent Eq. (29) fit (N s/m; NaN for
    plain); ``x_m`` (m) and ``correction_force_N`` (N, the band-limited F_cor minus that
    c_cor ẋ) are the points of Figs. 7b/8; ``spectrum_rad_s``/``spectrum_m`` the spectrum of
    the observed mass (Fig. 7a); ``k3_eq29_control`` and ``k3_eq30_control`` (N/m³) are the
    k3 of the control run through the identical pipeline (NaN unless computed, see
    :func:`chain_table`); ``first_mode_share`` is the share of the observed mass's spectral
    energy inside the first-mode band (dimensionless, Fig. 7a).
    """

    n_chains: int
    k1_eq29: float
    k3_eq29: float
    k1_eq30: float
    k2_eq30: float
    k3_eq30: float
    amplitude_m: float
    first_mode_rad_s: float
    band_rad_s: tuple[float, float]
    contact_stiffness_N_per_m: float
    rms_residual_eq29_N: float
    rms_residual_eq30_N: float
    observed_mass: int = 2
    impact_mass: int = DEFAULT_IMPACT_MASS
    linearised: bool = False
    fit_method: str = DEFAULT_FIT_METHOD
    damping_correction_N_s_per_m: float = math.nan
    k3_eq29_control: float = math.nan
    k3_eq30_control: float = math.nan
    x_m: np.ndarray = field(repr=False, compare=False, default_factory=lambda: np.zeros(0))
    correction_force_N: np.ndarray = field(repr=False, compare=False,
                                           default_factory=lambda: np.zeros(0))
    spectrum_rad_s: np.ndarray = field(repr=False, compare=False,
                                       default_factory=lambda: np.zeros(0))
    spectrum_m: np.ndarray = field(repr=False, compare=False,
                                   default_factory=lambda: np.zeros(0))
    highest_mode_rad_s: float = math.nan
    first_mode_share: float = math.nan

    def _scale(self, power: int) -> float:
        """Normalisation ``A^(power-1)/k_c`` of the coefficient of x^power (SI)."""
        kc = self.contact_stiffness_N_per_m
        return self.amplitude_m ** (power - 1) / kc if kc > 0 else math.nan

    k1_eq29_norm = _normalised("k1_eq29", 1, "k1/k_c of Eq. (29) (dimensionless).")
    k3_eq29_norm = _normalised("k3_eq29", 3, "k3 A²/k_c of Eq. (29) (dimensionless).")
    k1_eq30_norm = _normalised("k1_eq30", 1, "k1/k_c of Eq. (30) (dimensionless).")
    k2_eq30_norm = _normalised("k2_eq30", 2, "k2 A/k_c of Eq. (30) (dimensionless).")
    k3_eq30_norm = _normalised("k3_eq30", 3, "k3 A²/k_c of Eq. (30) (dimensionless).")

    def to_dict(self) -> dict:
        """JSON-ready dict of the fit.

        Returns
        -------
        dict
            ``chains``; ``eq29: {k1, k3}`` and ``eq30: {k1, k2, k3}`` (N/m, N/m², N/m³);
            their normalised forms (dimensionless); ``amplitude_m`` (m), ``first_mode_rad_s``
            and ``band_rad_s`` (rad/s), the observed and impact masses (1-based), the fit
            method and the damping correction (N s/m); NaN as None.
        """
        return {
            "chains": self.n_chains,
            "eq29": {"k1": self.k1_eq29, "k3": self.k3_eq29},
            "eq30": {"k1": self.k1_eq30, "k2": _json_float(self.k2_eq30),
                     "k3": self.k3_eq30},
            "eq29_normalised": {"k1": self.k1_eq29_norm, "k3": self.k3_eq29_norm},
            "eq30_normalised": {"k1": self.k1_eq30_norm,
                                "k2": _json_float(self.k2_eq30_norm),
                                "k3": self.k3_eq30_norm},
            "amplitude_m": self.amplitude_m,
            "first_mode_rad_s": self.first_mode_rad_s,
            "band_rad_s": list(self.band_rad_s),
            "observed_mass": self.observed_mass + 1,
            "impact_mass": self.impact_mass + 1,
            "fit_method": self.fit_method,
            "damping_correction_N_s_per_m": _json_float(self.damping_correction_N_s_per_m),
            "first_mode_share": _json_float(self.first_mode_share),
            "control_k3": {"eq29": _json_float(self.k3_eq29_control),
                           "eq30": _json_float(self.k3_eq30_control)},
        }


@dataclass(frozen=True)
class ChainTable:
    """Table 1 (and its Eq. (30) companion) for several chain counts.

    ``fits`` holds one :class:`ChainFit` per chain count, ``parameters`` the parameters used
    (SI), ``preset`` the caption they come from (None for custom parameters).
    """

    fits: tuple[ChainFit, ...]
    parameters: ChainParameters
    preset: str | None = None

    def __iter__(self):
        """Iterate over the fits, one per chain count."""
        return iter(self.fits)

    def __len__(self) -> int:
        """Number of chain counts."""
        return len(self.fits)

    def to_dict(self) -> list[dict]:
        """The table as JSON-ready data (the CLI's ``--json``).

        Returns
        -------
        list of dict
            :meth:`ChainFit.to_dict` of each chain count.
        """
        return [f.to_dict() for f in self.fits]

    def to_pandas(self):
        """The table indexed by chain count.

        Returns
        -------
        pandas.DataFrame
            Raw coefficients k1, k2, k3 (N/m, N/m², N/m³) of Eqs. (29) and (30), their
            normalised forms (dimensionless), the amplitude (m), the first mode (rad/s), its
            energy share and the control fits.
        """
        import pandas as pd

        rows = []
        for f in self.fits:
            rows.append({
                "chains": f.n_chains,
                "k1_eq29": f.k1_eq29, "k3_eq29": f.k3_eq29,
                "k1_eq30": f.k1_eq30, "k2_eq30": f.k2_eq30, "k3_eq30": f.k3_eq30,
                "k1_eq29_norm": f.k1_eq29_norm, "k3_eq29_norm": f.k3_eq29_norm,
                "k1_eq30_norm": f.k1_eq30_norm, "k2_eq30_norm": f.k2_eq30_norm,
                "k3_eq30_norm": f.k3_eq30_norm,
                "amplitude_m": f.amplitude_m, "first_mode_rad_s": f.first_mode_rad_s,
                "first_mode_share": f.first_mode_share,
                "k3_eq29_control": f.k3_eq29_control, "k3_eq30_control": f.k3_eq30_control,
            })
        return pd.DataFrame(rows).set_index("chains")


@dataclass(frozen=True)
class CouplingSweep:
    """Tables of Eq. (29) and Eq. (30) coefficients against coupling k and chain count.

    ``coupling_N_per_m`` (N/m) holds the couplings, ``chains`` the chain counts and
    ``tables`` one :class:`ChainTable` per coupling.
    """

    coupling_N_per_m: np.ndarray
    chains: tuple[int, ...]
    tables: tuple[ChainTable, ...]

    def monotone(self, which: str = "k3_eq29") -> np.ndarray:
        """Per k, whether a coefficient's magnitude falls strictly with every added chain.

        Parameters
        ----------
        which : str
            A :class:`ChainFit` field, e.g. ``"k3_eq29"`` (N/m³) or ``"k3_eq29_norm"``.

        Returns
        -------
        ndarray of bool, shape (n_couplings,)
        """
        out = []
        for table in self.tables:
            fits = sorted(table.fits, key=lambda f: f.n_chains)
            values = np.abs([getattr(f, which) for f in fits])
            out.append(bool(np.all(np.diff(values) < 0)))
        return np.array(out)

    def to_pandas(self):
        """The sweep as one long table.

        Returns
        -------
        pandas.DataFrame
            One row per (coupling k in N/m, chain count): the columns of
            :meth:`ChainTable.to_pandas` after ``coupling_N_per_m``.
        """
        import pandas as pd

        frames = []
        for k, table in zip(self.coupling_N_per_m, self.tables, strict=True):
            df = table.to_pandas().reset_index()
            df.insert(0, "coupling_N_per_m", k)
            frames.append(df)
        return pd.concat(frames, ignore_index=True)


def _band_share(omega_rad_s: np.ndarray, amplitude_m: np.ndarray,
                band_rad_s: tuple[float, float]) -> float:
    """Share of the spectral energy (DC excluded) inside ``band_rad_s`` (dimensionless)."""
    energy = amplitude_m[1:] ** 2
    in_band = (omega_rad_s[1:] >= band_rad_s[0]) & (omega_rad_s[1:] <= band_rad_s[1])
    return float(energy[in_band].sum() / energy.sum()) if energy.sum() > 0 else math.nan


def analyse_response(response: ChainResponse, parameters: ChainParameters | None = None, *,
                     observed_mass: int | None = None,
                     band_rad_s: tuple[float, float] | None = None,
                     taper_fraction: float = DEFAULT_TAPER_FRACTION,
                     edge_fraction: float = DEFAULT_EDGE_FRACTION,
                     skip_periods: float = DEFAULT_SKIP_PERIODS,
                     fit_method: str = DEFAULT_FIT_METHOD) -> ChainFit:
    """Reduce a simulated response by Eqs. (27)-(28) and fit Eqs. (29) and (30).

    Parameters
    ----------
    response : ChainResponse
        Simulated response of Eq. (24) (:func:`~estimator.contact.simulation.simulate_chain`).
    parameters : ChainParameters, optional
        m (kg), c (N s/m), k_c (N/m) of the reduced model; default: the captions'.
    observed_mass : int, optional
        Observed mass (0-based); default the mass with the largest first-mode share.
    band_rad_s : (float, float), optional
        Band of Eq. (28) (rad/s); default the first-mode band.
    taper_fraction, edge_fraction, skip_periods : float
        Record taper, band flanks and skipped first-mode periods (dimensionless), as in
        :func:`~estimator.contact.reduction.correction_force`.
    fit_method : {"consistent", "plain"}
        Regressors of the fit (:func:`~estimator.contact.reduction.fit_correction_force`).

    Returns
    -------
    ChainFit

    Raises
    ------
    ModelError
        Invalid argument or a failed fit.
    """
    p = parameters if parameters is not None else ChainParameters()
    fit_method = as_fit_method(fit_method)
    if observed_mass is not None:
        observed_mass = as_mass_index(observed_mass, response.system.n_dof, "observed_mass")
    cf = correction_force(response, p, mass_index=observed_mass, band_rad_s=band_rad_s,
                          taper_fraction=taper_fraction, edge_fraction=edge_fraction,
                          skip_periods=skip_periods)
    omega, amplitude = response_spectrum(response, cf.mass_index)   # for Fig. 7a
    (k1, k3), damping29, rms29 = fit_correction_force(cf, 29, fit_method)
    (c1, c2, c3), _, rms30 = fit_correction_force(cf, 30, fit_method)
    # Points for Figs. 7b/8: the part of the band-limited F_cor that x explains.
    force = cf.force_N if math.isnan(damping29) else cf.force_N - damping29 * cf.velocity_m_s
    return ChainFit(n_chains=response.system.n_chains, k1_eq29=float(k1), k3_eq29=float(k3),
                    k1_eq30=float(c1), k2_eq30=float(c2), k3_eq30=float(c3),
                    amplitude_m=cf.amplitude_m, first_mode_rad_s=cf.first_mode_rad_s,
                    band_rad_s=cf.band_rad_s,
                    contact_stiffness_N_per_m=p.contact_stiffness_N_per_m,
                    rms_residual_eq29_N=rms29, rms_residual_eq30_N=rms30,
                    observed_mass=cf.mass_index, impact_mass=response.impact_mass,
                    linearised=response.linearised, fit_method=fit_method,
                    damping_correction_N_s_per_m=damping29,
                    x_m=cf.x_m, correction_force_N=force,
                    spectrum_rad_s=omega, spectrum_m=amplitude,
                    highest_mode_rad_s=float(
                        linear_modes(response.system, response.equilibrium_m)[0][-1]),
                    first_mode_share=_band_share(omega, amplitude, cf.band_rad_s))


def analyse_chains(runs: Sequence[ChainRun], *, duration_s: float = DEFAULT_DURATION_S,
                   sample_interval_s: float = DEFAULT_SAMPLE_INTERVAL_S,
                   rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL,
                   **reduction) -> list[ChainFit]:
    """:func:`analyse_chain` for several runs, simulated together.

    The runs are integrated as one batch (:func:`~estimator.contact.simulation.
    simulate_chains`: shared steps, each run within its own tolerance), then each is reduced
    and fitted on its own. Each run's reduced model (m, c, k_c) is its own parameters'.

    Parameters
    ----------
    runs : sequence of ChainRun
        What to simulate: chain count, parameters (SI), struck mass, impulse, first-mode
        start, linearised control.
    duration_s, sample_interval_s : float
        Record length and output sampling interval (s).
    rtol, atol : float
        Integrator tolerances (relative; absolute in m and m/s).
    **reduction
        Passed to :func:`analyse_response`: ``observed_mass``, ``band_rad_s``,
        ``taper_fraction``, ``edge_fraction``, ``skip_periods``, ``fit_method``.

    Returns
    -------
    list of ChainFit
        One per run, in order.

    Raises
    ------
    ModelError
        Invalid argument or a failed simulation or fit.
    """
    runs = list(runs)
    # The reduction's arguments are checked before the (seconds-long) simulation.
    as_fit_method(reduction.get("fit_method", DEFAULT_FIT_METHOD))
    if reduction.get("observed_mass") is not None:
        for run in runs:
            as_mass_index(reduction["observed_mass"], MASSES_PER_CHAIN * run.n_chains,
                          "observed_mass")
    responses = simulate_chains(runs, duration_s=duration_s,
                                sample_interval_s=sample_interval_s, rtol=rtol, atol=atol)
    return [analyse_response(response, run.parameters, **reduction)
            for run, response in zip(runs, responses, strict=True)]


def analyse_chain(n_chains: int, parameters: ChainParameters | None = None, *,
                  duration_s: float = DEFAULT_DURATION_S,
                  sample_interval_s: float = DEFAULT_SAMPLE_INTERVAL_S,
                  impact_mass: int = DEFAULT_IMPACT_MASS,
                  linearised: bool = False, first_mode_velocity: float | None = None,
                  rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL,
                  **reduction) -> ChainFit:
    """Simulate Eq. (24) and fit Eqs. (29) and (30) for one chain count.

    Parameters
    ----------
    n_chains : int
        Number of chains.
    parameters : ChainParameters, optional
        Physical parameters (SI); default: Fig. 7 caption with the default k.
    duration_s, sample_interval_s : float
        Record length and output sampling interval (s).
    impact_mass : int
        Struck mass (0-based).
    linearised : bool
        Simulate the linearised control system instead.
    first_mode_velocity : float, optional
        Start on the first mode with this modal velocity (m kg^1/2 / s) instead of the
        impulse.
    rtol, atol : float
        Integrator tolerances (relative; absolute in m and m/s).
    **reduction
        Passed to :func:`analyse_response`: ``observed_mass``, ``band_rad_s``,
        ``taper_fraction``, ``edge_fraction``, ``skip_periods``, ``fit_method``.

    Returns
    -------
    ChainFit

    Raises
    ------
    ModelError
        Invalid argument or a failed simulation or fit.
    """
    run = ChainRun(n_chains=n_chains, parameters=parameters, impact_mass=impact_mass,
                   first_mode_velocity=first_mode_velocity, linearised=linearised)
    return analyse_chains([run], duration_s=duration_s, sample_interval_s=sample_interval_s,
                          rtol=rtol, atol=atol, **reduction)[0]


#: Options of :func:`chain_table` that differ per run of a batch (:class:`ChainRun`).
_RUN_OPTIONS = ("impact_mass", "first_mode_velocity", "linearised")


def _table_parameters(counts, k, preset, parameters, impulse_scale):
    """Chain counts, parameters (SI) and preset name of one table (validated)."""
    counts = tuple(counts)
    if not counts:
        raise ModelError("chains must list at least one chain count")
    counts = tuple(as_positive_int(n, "chains", error=ModelError) for n in counts)
    if parameters is None:
        parameters = ChainParameters.preset(preset)
        used_preset = preset
    else:
        used_preset = None
    if k is not None:
        parameters = parameters.with_coupling(k)
    if impulse_scale != 1.0:
        parameters = parameters.with_impulse_scale(impulse_scale)
    limit = min(len(parameters.preloads_N), len(parameters.impulses_N_s))
    for n in counts:
        if n > limit:
            raise ModelError(f"chains: {n} exceeds the {limit} chains the parameters define")
    return counts, parameters, used_preset


def chain_tables(tables: Sequence[Mapping], **options) -> list[ChainTable]:
    """Several :func:`chain_table` s, simulated as one batch.

    Every run of every table (and its control run) is integrated together
    (:func:`analyse_chains`): a Fig. 7 and a Fig. 8 table with their controls cost about one
    simulation of their most demanding chain count.

    Parameters
    ----------
    tables : sequence of mapping
        Per table, the keyword arguments of :func:`chain_table` that define it:
        ``chains``, ``k``, ``preset``, ``parameters``, ``control``, ``impulse_scale``.
    **options
        Shared by all tables, as the ``**options`` of :func:`chain_table`.

    Returns
    -------
    list of ChainTable
        In the order of ``tables``.

    Raises
    ------
    ModelError
        As :func:`chain_table`, or an unknown key in a table.
    """
    allowed = {"chains", "k", "preset", "parameters", "control", "impulse_scale"}
    run_options = {key: options.pop(key) for key in _RUN_OPTIONS if key in options}
    specs, runs = [], []
    for spec in tables:
        unknown = set(spec) - allowed
        if unknown:
            raise ModelError(f"chain_tables: unknown table key(s) {sorted(unknown)}")
        counts, parameters, used_preset = _table_parameters(
            spec.get("chains", (1, 2, 3, 4)), spec.get("k"), spec.get("preset", "fig7"),
            spec.get("parameters"), spec.get("impulse_scale", 1.0))
        control = bool(spec.get("control", False))
        specs.append((counts, parameters, used_preset, control))
        for n in counts:
            logger.info("contact chains: simulating %d chain(s), k = %g N/m", n,
                        parameters.coupling_stiffness_N_per_m)
            runs.append(ChainRun(n_chains=n, parameters=parameters, **run_options))
            if control:
                runs.append(ChainRun(n_chains=n, parameters=parameters,
                                     **{**run_options, "linearised": True}))
    fits = iter(analyse_chains(runs, **options))
    out = []
    for counts, parameters, used_preset, control in specs:
        table_fits = []
        for _ in counts:
            fit = next(fits)
            if control:
                base = next(fits)
                fit = dataclasses.replace(fit, k3_eq29_control=base.k3_eq29,
                                          k3_eq30_control=base.k3_eq30)
            table_fits.append(fit)
        out.append(ChainTable(fits=tuple(table_fits), parameters=parameters,
                              preset=used_preset))
    return out


def chain_table(chains: Iterable[int] = (1, 2, 3, 4), k: float | None = None,
                preset: str = "fig7", parameters: ChainParameters | None = None,
                control: bool = False, impulse_scale: float = 1.0,
                **options) -> ChainTable:
    """Table 1 of the paper (Eq. (29)) with the Eq. (30) coefficients, per chain count.

    The chain counts (and their control runs) are simulated as one batch
    (:func:`analyse_chains`).

    Parameters
    ----------
    chains : iterable of int
        Chain counts (each >= 1 and <= the number of preloads, 4 for the presets).
    k : float, optional
        Coupling stiffness (N/m); default that of ``parameters`` (or
        :data:`~estimator.contact.model.DEFAULT_COUPLING_N_PER_M`).
    preset : {"fig7", "fig8"}
        Caption whose P (N) and f0 (N s) are used (ignored when ``parameters`` is given).
    parameters : ChainParameters, optional
        Full parameter set (SI); ``k`` still overrides its coupling if given.
    control : bool
        Also run the linearised control system (``linearised=True`` of
        :func:`~estimator.contact.simulation.simulate_chain`) through the identical pipeline
        and store its k3 in ``k3_eq29_control`` / ``k3_eq30_control``. It is stepped
        exactly: milliseconds.
    impulse_scale : float
        Factor on every impulse f0 (dimensionless, > 0;
        :meth:`~estimator.contact.model.ChainParameters.with_impulse_scale`); 1 = the
        captions.
    **options
        Passed to :func:`analyse_chain` (``duration_s``, ``rtol``, ``impact_mass``, ...).

    Returns
    -------
    ChainTable

    Raises
    ------
    ModelError
        No chain count, a count outside what the parameters define, or a negative k.
    """
    return chain_tables([{"chains": chains, "k": k, "preset": preset,
                          "parameters": parameters, "control": control,
                          "impulse_scale": impulse_scale}], **options)[0]


def coupling_sweep(k_values: Sequence[float] = SWEEP_COUPLINGS_N_PER_M,
                   chains: Iterable[int] = (1, 2, 3, 4), preset: str = "fig7",
                   iterate: Callable[[list], Iterable] | None = None,
                   **options) -> CouplingSweep:
    """Recompute the table for several coupling stiffnesses k.

    Parameters
    ----------
    k_values : sequence of float
        Coupling stiffnesses (N/m, >= 0).
    chains : iterable of int
        Chain counts.
    preset : {"fig7", "fig8"}
        Caption parameters.
    iterate : callable, optional
        Wraps the k values while they are computed, e.g. the CLI's progress bar
        (:func:`estimator.cli.common.progress`).
    **options
        Passed to :func:`chain_table` (``impulse_scale``, ``control``) and
        :func:`analyse_chain`.

    Returns
    -------
    CouplingSweep
        ``.monotone()`` tells, per k, whether |k3| falls strictly with each added chain.

    Raises
    ------
    ModelError
        No k value or a negative one, or an error of :func:`chain_table`.
    """
    ks = np.array([as_nonnegative(k, "k_values", error=ModelError) for k in k_values])
    if ks.size == 0:
        raise ModelError("k_values must not be empty")
    counts = tuple(chains)
    tables = [chain_table(counts, k=float(k), preset=preset, **options)
              for k in (iterate(list(ks)) if iterate is not None else ks)]
    return CouplingSweep(coupling_N_per_m=ks, chains=counts, tables=tuple(tables))
