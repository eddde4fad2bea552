"""Tests of calibration.population: the hierarchical fit recovers a known population, says so
plainly with one bolt, flags outliers by file/row/column, and a damping outlier does not
inflate sigma_zeta. SYNTHETIC data from the project's beam solver, fixed seeds."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from calibration_cases import bare_config

from calibration.data import TrainingData, read_training_csv
from calibration.population import DEFAULT_SIGMA, OUTLIER_Z, calibrate_population
from estimator.exceptions import CalibrationError
from estimator.model.bolt import BoltModel

COMMON_STD = 0.01  # true bolt-to-bolt std of the common log-frequency scale
TAP_F, TAP_Z = 5e-4, 0.10  # true tap scatter of ln f and ln zeta
N_BOLTS, LEVELS_KN = 6, np.geomspace(0.8, 40.0, 10)
STD_RTOL = 0.30  # recovered common-scale std within 30 % of the drawn bolts' std
CORR_MIN = 0.8  # cross-mode correlation of a common-mode population
SIGMA_ZETA_RTOL = 0.20  # a 200x damping outlier moves sigma_zeta by less than this


def common_scale_population(config, rng, n_bolts=N_BOLTS):
    """Bolts that differ only by a common frequency scale exp(a_b): the density is scaled by
    exp(-2 a_b), which scales w0 (Eq. 6) and leaves p = N l^2/EI and zeta unchanged."""
    a = rng.normal(0.0, COMMON_STD, n_bolts)
    m = config.material
    bolts = [dataclasses.replace(config, material=dataclasses.replace(
        m, density_kg_m3=m.density_kg_m3 * np.exp(-2 * ab))) for ab in a]
    return training_rows(bolts, rng), a


def training_rows(bolts, rng):
    """SYNTHETIC training data: each bolt config tapped at LEVELS_KN, modes 1-3 and mode-1
    damping, with the tap scatter TAP_F, TAP_Z; one ``test`` per bolt (B1, B2, ...)."""
    t, f, z, tests = [], [], [], []
    for b, bolt in enumerate(bolts):
        modes = BoltModel(bolt).modes(LEVELS_KN * 1e3, n_modes=3)
        n = LEVELS_KN.size
        t.append(LEVELS_KN * 1e3)
        f.append(modes.frequency_hz.T * np.exp(rng.normal(0, TAP_F, (n, 3))))
        z.append(modes.damping_ratio[0] * np.exp(rng.normal(0, TAP_Z, n)))
        tests += [f"B{b + 1}"] * n
    return TrainingData.from_arrays(np.concatenate(t), np.vstack(f), np.concatenate(z),
                                    test=tests)


def write_csv(path, data):
    """The training data as a CSV (SYNTHETIC), with a comment line first."""
    with open(path, "w") as fh:
        fh.write("# SYNTHETIC test data\n")
        data.to_pandas().to_csv(fh, index=False, na_rep="")
    return path


@pytest.fixture(scope="module")
def config():
    # Few free coefficients: the test is about the population part, not the boundary law.
    cfg = bare_config()
    return dataclasses.replace(cfg, calibration={
        "free_parameters": {"c4": None, "cbar_u": None, "d_e": None}, "multistart": 2})


@pytest.fixture(scope="module")
def population(config):
    data, a = common_scale_population(config, np.random.default_rng(2024))
    res = calibrate_population(config, data, rng=np.random.default_rng(0))
    return data, a, res


@pytest.fixture(scope="module")
def outlier_case(config, population, tmp_path_factory):
    data, _, _ = population
    z = data.damping_ratio.copy()
    f2 = data.frequency_2_hz.copy()
    z[7] *= 200.0  # damping 200x the others
    f2[23] *= 1.05  # a 5 % frequency outlier in mode 2 (100 tap sigma)
    bad = dataclasses.replace(data, damping_ratio=z, frequency_2_hz=f2)
    path = write_csv(tmp_path_factory.mktemp("outliers") / "train.csv", bad)
    csv_data = read_training_csv(path)
    res = calibrate_population(config, csv_data, rng=np.random.default_rng(0))
    kept = calibrate_population(config, csv_data, rng=np.random.default_rng(0),
                                keep_outliers=True, loss="linear")
    return path, res, kept


@pytest.mark.slow
class TestRecovery:
    def test_common_scale_std(self, population):
        _, a, res = population
        assert res.n_bolts == N_BOLTS and res.modes == [1, 2, 3]
        assert res.random_effects["ln_w0_scale"] == pytest.approx(np.std(a), rel=STD_RTOL)

    def test_tap_scatter(self, population):
        _, _, res = population
        for k in ("ln_f1", "ln_f2", "ln_f3"):
            assert res.tap_std[k] == pytest.approx(TAP_F, rel=0.35)
        assert res.tap_std["ln_zeta1"] == pytest.approx(TAP_Z, rel=0.25)

    def test_cross_mode_correlation(self, population):
        _, a, res = population
        pop = res.population
        assert pop.observables == ("ln_f1", "ln_f2", "ln_f3", "ln_zeta1")
        b = pop.between_bolt_cov
        sd = np.sqrt(np.einsum("nii->ni", b))
        corr = b / (sd[:, :, None] * sd[:, None, :])
        assert np.all(corr[:, 0, 1] > CORR_MIN) and np.all(corr[:, 0, 2] > CORR_MIN)
        # the common scale is the bolt-to-bolt std of ln f1 at high tension: the posterior
        # mean of its variance (calibration.spread_posterior), which a new bolt's spread
        # uses, lies above the most likely one of 6 bolts (their sample std) and below the
        # flat-prior posterior mean S / (n - 4), 1.73x the sample std
        w0 = res.spread.effects.index("ln_w0_scale")
        assert sd[-1, 0] == pytest.approx(res.spread.sigma_mean[w0], rel=0.1)
        assert np.std(a) < sd[-1, 0] < np.sqrt(N_BOLTS / (N_BOLTS - 4)) * np.std(a)

    def test_section_and_discrepancy(self, population):
        _, _, res = population
        pop = res.config.population
        assert pop is res.population and not pop.default_between_bolt
        assert pop.tension_kN.size >= 8 and np.all(np.diff(pop.tension_kN) > 0)
        assert np.all(np.linalg.eigvalsh(pop.mean_cov) > -1e-12)
        # discrepancy = mode-1 tap + bolt scatter (for single-curve consumers)
        disc = res.config.discrepancy
        assert disc.frequency_rel_std == pytest.approx(
            np.hypot(res.tap_std["ln_f1"], np.sqrt(np.median(pop.between_bolt_cov[:, 0, 0]))))
        assert res.outliers == []
        assert "ln_w0_scale" in res.summary() and "correlation" in res.summary()
        table = res.to_pandas()
        assert set(table["group"]) == {"type coefficient", "between-bolt std", "tap std"}


@pytest.mark.slow
class TestFactorForm:
    """The section stores Z(N), Sigma, J(N), C (the tracker's persistent state)."""

    def test_factors_reproduce_the_covariances(self, population):
        res = population[2]
        pop = res.population
        # the fitted effects, then the second-order pseudo-effects (TestSecondOrderSpread)
        q = len(res.random_effects)
        assert pop.has_factors and pop.random_effects[:q] == tuple(res.random_effects)
        assert all("*" in e for e in pop.random_effects[q:])
        z, sig = pop.random_effects_design, pop.random_effects_cov
        np.testing.assert_allclose(np.einsum("nia,ab,njb->nij", z, sig, z),
                                   pop.between_bolt_cov, rtol=1e-6, atol=1e-14)
        j, c = pop.mean_design, pop.mean_parameter_cov
        np.testing.assert_allclose(np.einsum("nia,ab,njb->nij", j, c, j), pop.mean_cov,
                                   rtol=1e-6, atol=1e-14)
        # The common frequency scale is a column of ones on every ln f, zeros on ln zeta.
        w0 = pop.random_effects.index("ln_w0_scale")
        np.testing.assert_array_equal(z[:, :-1, w0], 1.0)
        np.testing.assert_array_equal(z[:, -1, w0], 0.0)

    def test_tap_scatter_is_not_persistent_when_it_is_tap_scatter(self, population):
        # The world's tap scatter is independent between levels and its bolts differ only by
        # the common scale the random effects hold: no share of it persists along a bolt.
        share = population[2].population.tap_persistent_share
        assert share.shape == (4,) and np.all(share[:3] < 0.3), share


class TestOutliers:
    def test_flagged_by_file_row_and_column(self, outlier_case):
        path, res, _ = outlier_case
        where = {(o.row, o.column) for o in res.outliers}
        # CSV line = header comment (1) + header (2) + index + 1
        assert (7 + 3, "damping_ratio") in where
        assert (23 + 3, "frequency_2_hz") in where
        assert len(res.outliers) == 2
        for o in res.outliers:
            assert o.file == str(path) and abs(o.robust_z) > OUTLIER_Z and o.excluded
            assert str(path) in str(o) and f"row {o.row}" in str(o)

    def test_damping_outlier_does_not_inflate_sigma_zeta(self, population, outlier_case):
        _, _, clean = population
        _, res, kept = outlier_case
        s0 = clean.tap_std["ln_zeta1"]
        assert abs(res.tap_std["ln_zeta1"] / s0 - 1) < SIGMA_ZETA_RTOL
        assert abs(res.config.discrepancy.damping_log_std
                   / clean.config.discrepancy.damping_log_std - 1) < SIGMA_ZETA_RTOL
        # opting out keeps the row: then it does inflate the scatter, and is still flagged
        assert kept.tap_std["ln_zeta1"] > 1.5 * s0
        assert {o.column for o in kept.outliers} >= {"damping_ratio"}
        assert not any(o.excluded for o in kept.outliers)


class TestOneBolt:
    def test_default_between_bolt(self, config, caplog):
        data, _ = common_scale_population(config, np.random.default_rng(5), n_bolts=1)
        res = calibrate_population(config, data, rng=np.random.default_rng(0))
        pop = res.population
        assert pop.default_between_bolt and pop.n_bolts == 1 and pop.modes == (1,)
        assert res.random_effects["ln_w0_scale"] == DEFAULT_SIGMA["ln_w0_scale"]
        assert any("ONE BOLT ONLY" in n for n in res.notes)
        assert "ONE BOLT ONLY" in res.summary()
        assert "ONE BOLT ONLY" in caplog.text
        # the conservative default covers the tolerance spread of the common scale
        b, m = pop.covariance_at(20e3)
        assert np.sqrt(b[0, 0]) >= DEFAULT_SIGMA["ln_w0_scale"] * 0.99
        assert np.sqrt(b[0, 0] + m[0, 0]) > 0.02


class TestBoundaryEffects:
    def test_the_config_chooses_the_boundary_random_effects(self, config):
        # calibration.boundary_effects: a subset of Eq. (20)'s coefficients gets a per-bolt
        # random effect (the others are the type's only); default all four.
        from calibration.population import BOUNDARY_EFFECT_NAMES, boundary_effects

        assert boundary_effects(config) == BOUNDARY_EFFECT_NAMES
        assert len(BOUNDARY_EFFECT_NAMES) == 4
        chosen = dataclasses.replace(config, calibration={
            **(config.calibration or {}), "boundary_effects": ["ln_kn_onset", "ln_kn_scale"]})
        assert boundary_effects(chosen) == ("ln_kn_scale", "ln_kn_onset")  # canonical order
        data, _ = common_scale_population(config, np.random.default_rng(4), n_bolts=3)
        res = calibrate_population(chosen, data, rng=np.random.default_rng(0))
        eff = set(res.random_effects)
        assert {"ln_kn_scale", "ln_kn_onset"} <= eff
        assert not eff & {"ln_kn_softening", "ln_kn_recovery"}
        # the second-order pseudo-effects are those of the chosen pair only
        assert sum("*" in e for e in res.population.random_effects) == 3


class TestFewBolts:
    def test_the_report_says_few_bolts_underestimate_the_spread(self):
        from calibration.population import FEW_BOLTS, _note_few_bolts

        notes = []
        _note_few_bolts(5, [1, 2, 3], notes)
        assert len(notes) == 1 and notes[0].startswith("5 bolts: a few bolts resemble")
        assert "--lowest-mode-only" in notes[0]
        for n, modes in ((1, [1, 2]), (FEW_BOLTS, [1, 2, 3]), (5, [1])):
            quiet = []
            _note_few_bolts(n, modes, quiet)
            assert quiet == [], (n, modes)


class TestErrors:
    def test_bad_loss(self, config):
        data, _ = common_scale_population(config, np.random.default_rng(1), n_bolts=2)
        with pytest.raises(CalibrationError, match="loss must be one of"):
            calibrate_population(config, data, rng=np.random.default_rng(0), loss="l7")


def boundary_population(config, rng, n_bolts=6, log_sd=0.4):
    """Bolts that differ only in the boundary stiffness scale c1 of Eq. (20), lognormal with
    std ``log_sd`` (40 %: where g is far from linear in ln c1 at low tension)."""
    a = rng.normal(0.0, log_sd, n_bolts)
    c1 = config.parameters()["c1"]
    return training_rows([config.replace_parameters(c1=c1 * np.exp(ab)) for ab in a], rng), a


@pytest.fixture(scope="module")
def conditional_fits(config):
    """The same boundary population fitted with (default) and without the conditional
    linearisation."""
    import calibration.population as population

    data, a = boundary_population(config, np.random.default_rng(7))
    foce = calibrate_population(config, data, rng=np.random.default_rng(0))
    population.CONDITIONAL_LINEARISATION = False
    try:
        fo = calibrate_population(config, data, rng=np.random.default_rng(0))
    finally:
        population.CONDITIONAL_LINEARISATION = True
    return a, foce, fo


@pytest.mark.slow
class TestConditionalLinearisation:
    """Bolts 40 % apart in c1: linearised about each bolt's own conditional mode (the
    default), the fit's tap stds are the world's; linearised about the type's mean (first
    order) the curvature of g in ln c1 goes into the tap noise."""

    def test_tap_stds_and_spread(self, conditional_fits):
        a, foce, fo = conditional_fits
        for k in ("ln_f1", "ln_f2", "ln_f3"):
            assert foce.tap_std[k] == pytest.approx(TAP_F, rel=0.3), foce.tap_std
        assert fo.tap_std["ln_f3"] > 1.2 * TAP_F, fo.tap_std
        # the boundary spread lands on the c1 effect, closer to the bolts' own than first order
        sd = np.std(a)
        found = foce.random_effects["ln_kn_scale"]
        assert abs(found / sd - 1) < abs(fo.random_effects["ln_kn_scale"] / sd - 1)
        assert found == pytest.approx(sd, rel=0.4)
        assert foce.nll < fo.nll - 20.0


LENGTH_STD = 0.01  # true bolt-to-bolt std of ln l (length population)
RHO_MAX = -0.7  # fitted correlation of ln_w0_scale and ln_tension_scale when l varies alone


def length_population(config, rng, n_bolts=N_BOLTS):
    """Bolts that differ only in their length l exp(a_b): w0 ~ 1/l^2 and p/N ~ l^2 (Eq. 6),
    so ln w0 moves by -2 a_b and ln p by +2 a_b: the geometric pair is correlated -1."""
    a = rng.normal(0.0, LENGTH_STD, n_bolts)
    g = config.geometry
    bolts = [dataclasses.replace(config, geometry=dataclasses.replace(
        g, length_m=g.length_m * np.exp(ab))) for ab in a]
    return training_rows(bolts, rng), a


@pytest.fixture(scope="module")
def length_fit(config):
    data, a = length_population(config, np.random.default_rng(11))
    return a, calibrate_population(config, data, rng=np.random.default_rng(0))


@pytest.mark.slow
class TestGeometricPair:
    """E, l and d move w0 and the tension scale together (CORRELATED_GEOMETRY)."""

    def test_length_population_is_anticorrelated(self, length_fit):
        a, res = length_fit
        cov = res.extras["random_effects_cov"]
        i, j = res.extras["effects"].index("ln_w0_scale"), res.extras["effects"].index(
            "ln_tension_scale")
        rho = cov[i, j] / np.sqrt(cov[i, i] * cov[j, j])
        assert rho < RHO_MAX, (rho, res.random_effects)
        # the w0 part: 2 x the rms of the drawn ln l offsets
        assert np.sqrt(cov[i, i]) == pytest.approx(2 * np.sqrt(np.mean(a**2)), rel=STD_RTOL)
        # the stored Sigma is the posterior mean of the fitted one (the tables' Sigma), and
        # Z Sigma Z^T reproduces the table
        pop = res.population
        q = cov.shape[0]
        tables = res.extras["random_effects_cov_tables"]
        np.testing.assert_allclose(tables, res.spread.cov_mean, rtol=1e-12)
        np.testing.assert_allclose(pop.random_effects_cov[:q, :q], tables, rtol=1e-6,
                                   atol=1e-15)
        post = tables[i, j] / np.sqrt(tables[i, i] * tables[j, j])
        assert post < RHO_MAX, post

    def test_nll_gradient_in_the_spread_matches_finite_differences(self, config, length_fit):
        from calibration import population as P

        _, res = length_fit
        modes = res.modes
        effects = P._effects(modes, P.BOUNDARY_EFFECT_NAMES)
        problem, _ = P._build_problem(config, res.data, res.least_squares, effects, modes,
                                      False)
        assert problem.pair is not None and problem.n_spread == len(effects) + 1
        free_map = {f.name: f for f in res.least_squares.free}
        s0, t0 = P._initial_spread(problem, problem.base_values)
        x = P._initial_x(problem, free_map, problem.base_values, s0, t0)
        u = len(problem.names) + len(effects)
        x[u] = np.arctanh(-0.6)  # a correlated point
        z = problem.linearise(problem.values_of(problem.unpack(x)[0]))
        _, grad = problem.nll(x, z, True)
        for i in range(len(problem.names), len(x)):
            h = 1e-6
            xp, xm = x.copy(), x.copy()
            xp[i] += h
            xm[i] -= h
            fd = (problem.nll(xp, z) - problem.nll(xm, z)) / (2 * h)
            assert grad[i] == pytest.approx(fd, rel=1e-4, abs=1e-5), (i, grad[i], fd)

    def test_report_prints_the_correlation(self, length_fit):
        from calibration.report import geometric_correlation, population_dict

        _, res = length_fit
        rho = geometric_correlation(res)
        assert rho < RHO_MAX
        assert f"ln_tension_scale (E, l, d move both): {rho:+.2f}" in res.summary()
        assert population_dict(res)["geometric_correlation"] == pytest.approx(rho)


@pytest.mark.slow
class TestSecondOrderSpread:
    """The second-order part of a new bolt's spread (calibration.population._second_order)."""

    def test_hessian_matches_direct_beam_solves(self, config):
        from calibration import population as P

        values = config.parameters()
        names = ["c1", "c3"]
        t = np.array([1e3, 10e3])
        box = P._box(values, {n: (np.log(values[n]) - 1.0, np.log(values[n]) + 1.0)
                              for n in names}, P.BOUNDARY_EFFECT_NAMES)
        obs = P._Observables(config, t, [1, 2, 3], box)
        hess = obs.hessian(values, names)  # (n, d, 2, 2)
        h = 0.05

        def g(da, db):
            cfg = config.replace_parameters(c1=values["c1"] * np.exp(da),
                                            c3=values["c3"] * np.exp(db))
            m = BoltModel(cfg).modes(t, 3)
            return np.column_stack([np.log(m.frequency_hz.T), np.log(m.damping_ratio[0])])

        direct_aa = (g(2 * h, 0) - 2 * g(0, 0) + g(-2 * h, 0)) / (4 * h * h)
        direct_ab = (g(h, h) - g(h, -h) - g(-h, h) + g(-h, -h)) / (4 * h * h)
        np.testing.assert_allclose(hess[:, :3, 0, 0], direct_aa[:, :3], rtol=0.02, atol=1e-5)
        np.testing.assert_allclose(hess[:, :3, 0, 1], direct_ab[:, :3], rtol=0.02, atol=1e-5)
        np.testing.assert_allclose(hess[..., 0, 1], hess[..., 1, 0])

    def test_pseudo_effects_join_the_factor_form(self, length_fit):
        _, res = length_fit
        pop = res.population
        pairs = [e for e in pop.random_effects if "*" in e]
        coef = [e for e in res.extras["effects"] if e.startswith("ln_kn_")]
        assert len(pairs) == len(coef) * (len(coef) + 1) // 2
        z, sig = pop.random_effects_design, pop.random_effects_cov
        np.testing.assert_allclose(np.einsum("niq,qr,njr->nij", z, sig, z),
                                   pop.between_bolt_cov, rtol=1e-6, atol=1e-14)
        # Isserlis: Var(delta_a^2 - Sigma_aa) = 2 Sigma_aa^2
        q = len(res.extras["effects"])
        a = res.extras["effects"].index(coef[0])
        k = pop.random_effects.index(f"{coef[0]}*{coef[0]}")
        assert sig[k, k] == pytest.approx(
            2 * res.extras["random_effects_cov_tables"][a, a] ** 2, rel=1e-6, abs=1e-30)
        assert np.all(sig[:q, q:] == 0)
