"""The dimensional bolt (Eqs. 6, 20, 21, 23) and its tabulated surrogate."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

import estimator
from estimator.model.beam import solve_modes
from estimator.model.bolt import (
    BoltModel,
    boundary_coefficients,
    load_bolt,
    nondimensional_tension,
    normal_stiffness,
    section_properties,
)
from estimator.model.config import load_config

SURROGATE_F_RTOL = 1e-6  # issue requirement
SURROGATE_ZETA_RTOL = 1e-3
BOLTS = ["M12x260", "M12x140"]


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("BOLT_TENSION_CACHE", str(tmp_path / "cache"))


@pytest.fixture(scope="module", params=BOLTS)
def bolt(request):
    return BoltModel(load_config(request.param))


class TestSectionAndLaws:
    def test_section_properties_of_the_m12_shank(self):
        s = section_properties(0.2535, 0.012, 207e9, 7850.0)
        # EI = E pi d^4/64, rho A = rho pi d^2/4, w0 = sqrt(EI/(rho A l^4)) (Eq. 6)
        assert s.bending_stiffness_nm2 == pytest.approx(210.7003, rel=1e-6)
        assert s.mass_per_length_kg_m == pytest.approx(0.887814, rel=1e-6)
        assert s.omega0_rad_s == pytest.approx(239.7263, rel=1e-6)

    def test_nondimensional_tension(self):
        # p = N l^2 / EI: 10 kN on the long bolt.
        assert nondimensional_tension(1e4, 0.2535, 210.70033609) == pytest.approx(3.049939,
                                                                                   rel=1e-5)

    def test_normal_stiffness_limits(self):
        # Eq. (20): zero at zero tension, c1 at high tension, c1 c2 p/(1+c3) at small p.
        assert normal_stiffness(0.0, 2e5, 0.35, 20, 0.8) == 0.0
        assert normal_stiffness(200.0, 2e5, 0.35, 20, 0.8) == pytest.approx(2e5, rel=1e-12)
        assert normal_stiffness(1e-6, 2e5, 0.35, 20, 0.8) == pytest.approx(
            2e5 * 0.35e-6 / 21, rel=1e-5)

    def test_boundary_coefficients_eq21_eq23(self):
        bc = boundary_coefficients(2.0, 2e5, 0.35, 20, 0.8, c_u=2.0, c_theta=0.5,
                                   cbar_u=1e-3, cbar_theta=4e-3)
        kn = normal_stiffness(2.0, 2e5, 0.35, 20, 0.8)
        assert bc.k_u == pytest.approx(2 * kn) and bc.k_theta == pytest.approx(0.5 * kn)
        assert bc.d_u == pytest.approx(2e-3 * kn) and bc.d_theta == pytest.approx(2e-3 * kn)


class TestBoltModel:
    def test_scalar_and_array_inputs(self, bolt):
        f = bolt.frequency_hz(10e3)
        assert isinstance(f, float)
        arr = bolt.frequency_hz(np.array([[5e3, 10e3]]), mode=2)
        assert arr.shape == (1, 2)
        assert bolt.damping_ratio(np.array([10e3]))[0] == pytest.approx(
            bolt.damping_ratio(10e3))

    def test_high_tension_approaches_the_clamped_tensioned_beam(self, bolt):
        tension = 40e3
        p = float(bolt.p(tension))
        clamped = solve_modes(p, np.inf, np.inf, n_modes=1).omega[0]
        f_clamped = bolt.section.omega0_rad_s * clamped / (2 * np.pi)
        f = bolt.frequency_hz(tension)
        assert f < f_clamped  # finite springs are softer
        assert f == pytest.approx(f_clamped, rel=5e-3)

    def test_first_mode_continuous_and_monotone_over_the_range(self, bolt):
        u = np.linspace(1e-3, 1.0, 1500)
        tension = u**2 * bolt.tension_range_N[1]
        f = bolt.modes(tension, 3).frequency_hz
        for m in range(3):
            assert np.all(np.diff(f[m]) > 0), f"mode {m + 1} not increasing"
            # No jumps: no step exceeds 2 % of the mode's span on this fine grid.
            assert np.max(np.diff(f[m])) < 0.02 * (f[m, -1] - f[m, 0])
        assert np.all(f[0] < f[1]) and np.all(f[1] < f[2])

    def test_damping_falls_as_the_boundary_clamps(self, bolt):
        # Boundary damping dominates at low tension and fades as the ends clamp (Sec. 4).
        zeta = bolt.modes(np.linspace(2e3, 20e3, 30), 1).damping_ratio[0]
        assert np.all(zeta > 0) and np.all(np.diff(zeta) < 0)
        assert zeta[0] > 1.5 * zeta[-1]

    def test_bad_tension(self, bolt):
        with pytest.raises(ValueError, match="tension_N"):
            bolt.frequency_hz(-1.0)
        with pytest.raises(ValueError, match="tension_N"):
            bolt.modes([np.nan])

    def test_load_bolt_by_name_anywhere_and_by_path(self, tmp_path, monkeypatch):
        monkeypatch.chdir(tmp_path)
        assert estimator.load_bolt("M12x260").name == "M12x260"
        data = load_config("M12x140").to_dict()
        data["name"] = "custom"
        path = tmp_path / "custom.yaml"
        path.write_text(yaml.safe_dump(data))
        assert load_bolt(path).name == "custom"
        data["boundary"]["c1"] = 1e5
        path.write_text(yaml.safe_dump(data) + "\n")  # edited config is reloaded
        assert load_bolt(str(path)).config.boundary.c1 == 1e5

    def test_model_uncertainty_defaults_and_predictive_file(self, tmp_path):
        import dataclasses

        cfg = dataclasses.replace(load_config("M12x260"), posterior=None)
        bolt = BoltModel(cfg)
        f_rel, z_log = bolt.model_uncertainty(np.array([1e3, 2e4]))
        np.testing.assert_allclose(f_rel, cfg.discrepancy.frequency_rel_std)
        np.testing.assert_allclose(z_log, cfg.discrepancy.damping_log_std)
        np.savez(tmp_path / "pred.npz", tension_N=np.array([0.0, 45e3]),
                 frequency_rel_std=np.array([[3e-3, 3e-3]]),
                 damping_log_std=np.array([[0.2, 0.2]]))
        data = cfg.to_dict()
        data["posterior"] = {"predictive_file": "pred.npz"}
        (tmp_path / "b.yaml").write_text(yaml.safe_dump(data))
        bolt2 = BoltModel(load_config(tmp_path / "b.yaml"))
        f_rel, z_log = bolt2.model_uncertainty(1e4)
        assert f_rel == pytest.approx(np.hypot(cfg.discrepancy.frequency_rel_std, 3e-3))
        assert z_log == pytest.approx(np.hypot(cfg.discrepancy.damping_log_std, 0.2))


class TestSurrogate:
    def test_matches_direct_solve(self, bolt):
        sur = bolt.surrogate()
        rng = np.random.default_rng(7)
        hi = bolt.tension_range_N[1]
        tension = np.concatenate([rng.uniform(0, hi, 150), hi * 10 ** rng.uniform(-7, 0, 60),
                                  [hi]])
        direct = bolt.modes(tension)
        f, zeta = sur.evaluate(tension)
        assert np.max(np.abs(f / direct.frequency_hz - 1)) < SURROGATE_F_RTOL
        assert np.max(np.abs(zeta / direct.damping_ratio - 1)) < SURROGATE_ZETA_RTOL

    def test_outside_the_table_is_nan(self, bolt):
        sur = bolt.surrogate()
        f, zeta = sur.evaluate(np.array([-1.0, 2 * sur.table_max_N]))
        assert np.all(np.isnan(f)) and np.all(np.isnan(zeta))

    def test_zero_tension_is_the_continuous_limit(self, bolt):
        sur = bolt.surrogate()
        f0, z0 = sur.evaluate(0.0)
        assert np.all(np.isfinite(f0)) and np.all(z0 > 0)
        assert f0[0] < 0.05 * bolt.frequency_hz(1e3)  # rigid-like mode: f -> 0 as N -> 0

    def test_derivative_matches_finite_differences(self, bolt):
        sur = bolt.surrogate()
        for tension in (2e3, 10e3, 30e3):
            h = 1.0
            fd = (sur.frequency_hz(tension + h) - sur.frequency_hz(tension - h)) / (2 * h)
            assert sur.dfrequency_dtension(tension) == pytest.approx(fd, rel=1e-4)

    def test_disk_cache_round_trip(self, tmp_path, monkeypatch):
        monkeypatch.setenv("BOLT_TENSION_CACHE", str(tmp_path / "c2"))
        a = BoltModel(load_config("M12x140")).surrogate()
        files = list((tmp_path / "c2").glob("M12x140-*.npz"))
        assert len(files) == 1
        b = BoltModel(load_config("M12x140")).surrogate()
        np.testing.assert_array_equal(a.frequency_nodes_hz, b.frequency_nodes_hz)
        monkeypatch.setenv("BOLT_TENSION_CACHE", "off")
        BoltModel(load_config("M12x140")).surrogate()
        assert len(list((tmp_path / "c2").glob("*.npz"))) == 1

    def test_band_contains_the_range(self, bolt):
        lo, hi = bolt.frequency_band_hz(1, margin=0.0)
        f = bolt.surrogate().frequency_hz(np.linspace(0.05, 1, 50) * bolt.tension_range_N[1])
        assert lo <= f.min() and f.max() <= hi * (1 + 1e-12)

    def test_mode_argument(self, bolt):
        with pytest.raises(ValueError, match="mode"):
            bolt.surrogate().frequency_hz(1e3, mode=9)


class TestPopulation:
    def test_population_defaults_to_the_config_section(self):
        import dataclasses

        cfg = load_config("M12x260")
        assert BoltModel(cfg).population is cfg.population
        bare = dataclasses.replace(cfg, population=None)
        assert BoltModel(bare).population is None

    def test_population_override(self):
        from estimator.model.config import Population

        grid = np.linspace(0.0, 45.0, 9)
        pop = Population(n_bolts=3, modes=(1,), observables=("ln_f1",), tension_kN=grid,
                         between_bolt_cov=np.full((9, 1, 1), 1e-4),
                         mean_cov=np.zeros((9, 1, 1)), tap_std=np.array([1e-3]),
                         method="test")
        assert BoltModel(load_config("M12x260"), population=pop).population is pop

    def test_nondimensional_tension_keyword(self):
        assert nondimensional_tension(tension_N=2e4, length_m=0.2535,
                                      bending_stiffness_nm2=210.70033609) == pytest.approx(
            2 * 3.049939, rel=1e-5)
