"""Bolt-type configs: schema validation with errors that name the field and the file."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import yaml

from estimator.model.config import (
    ConfigError,
    dump_config,
    load_config,
    parse_config,
    shipped_bolts,
    shipped_config_path,
)

VALID = {
    "name": "T1",
    "geometry": {"length_m": 0.2535, "diameter_m": 0.012},
    "material": {"youngs_modulus_pa": 207.0e9, "density_kg_m3": 7850.0},
    "boundary": {"c1": 2.0e5, "c2": 0.35, "c3": 20.0, "c4": 0.8, "c_u": 1.0, "c_theta": 1.0},
    "damping": {"cbar_u": 1.2e-3, "cbar_theta": 1.2e-3, "d_e": 5.0e-3, "d_i": 0.0},
    "tension_range_kN": [0.0, 45.0],
}


def write(tmp_path: Path, data, name="bolt.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data) if not isinstance(data, str) else data)
    return path


def variant(**changes):
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in VALID.items()}
    for dotted, value in changes.items():
        parts = dotted.split("__")
        target = data
        for part in parts[:-1]:
            target = target[part]
        if value is KeyError:
            del target[parts[-1]]
        else:
            target[parts[-1]] = value
    return data


class TestShippedConfigs:
    def test_both_bolts_ship(self):
        assert {"M12x260", "M12x140"} <= set(shipped_bolts())

    @pytest.mark.parametrize("name, length", [("M12x260", 0.2535), ("M12x140", 0.127)])
    def test_calibrated_on_a_synthetic_population(self, name, length):
        import numpy as np

        from calibration.synthetic import nominal_config
        from estimator.model.bolt import BoltModel

        cfg = load_config(name)
        assert cfg.geometry.length_m == length and cfg.geometry.diameter_m == 0.012
        assert cfg.material.youngs_modulus_pa == 207e9
        assert cfg.tension_range_kN == (0.0, 45.0)
        assert cfg.synthetic and cfg.calibration["training_data"] == f"training/{name}.csv"
        assert cfg.posterior["samples_file"] == f"{name}.posterior.npz"
        pop = cfg.population
        assert pop.n_bolts == 5 and pop.modes == (1, 2, 3) and not pop.default_between_bolt
        assert pop.observables == ("ln_f1", "ln_f2", "ln_f3", "ln_zeta1")
        # The type's mean curves lie within 3 between-bolt stds of the caption model at the
        # centre of the population that generated the training data.
        tension = np.linspace(2e3, 40e3, 12)
        fitted = BoltModel(cfg).modes(tension, 3)
        centre = BoltModel(nominal_config(cfg)).modes(tension, 3)
        between, mean = pop.covariance_at(tension)
        std = np.sqrt(np.einsum("nii->ni", between + mean))
        dev = np.log(fitted.frequency_hz / centre.frequency_hz).T
        assert np.all(np.abs(dev) < 3 * std[:, :3])
        # most of the spread is common to the modes
        corr = between[:, 0, 1] / np.sqrt(between[:, 0, 0] * between[:, 1, 1])
        assert np.all(corr[tension > 5e3] > 0.8)

    def test_name_resolves_from_any_directory(self, tmp_path, monkeypatch):
        monkeypatch.chdir(tmp_path)
        assert load_config("M12x140").name == "M12x140"
        assert shipped_config_path("M12x260").is_file()


class TestLoadConfig:
    def test_valid_file_round_trip(self, tmp_path):
        cfg = load_config(write(tmp_path, VALID))
        assert cfg.boundary.c1 == 2e5 and cfg.tension_range_N == (0.0, 45e3)
        out = dump_config(cfg, tmp_path / "copy.yaml", header="copy")
        again = load_config(out)
        assert again == cfg
        assert out.read_text().startswith("# copy")

    def test_numeric_strings_from_yaml11_are_accepted(self, tmp_path):
        text = yaml.safe_dump(VALID).replace("207000000000.0", "207.0e9")
        assert "207.0e9" in text
        assert load_config(write(tmp_path, text)).material.youngs_modulus_pa == 207e9

    @pytest.mark.parametrize("changes, field", [
        ({"boundary__c1": KeyError}, "boundary.c1"),
        ({"geometry": KeyError}, "geometry"),
        ({"tension_range_kN": KeyError}, "tension_range_kN"),
        ({"damping__d_e": -1e-3}, "damping.d_e"),
        ({"geometry__length_m": 0.0}, "geometry.length_m"),
        ({"boundary__c3": "twenty"}, "boundary.c3"),
        ({"boundary__c3": True}, "boundary.c3"),
        ({"boundary__c5": 1.0}, "boundary.c5"),
        ({"colour": "blue"}, "colour"),
        ({"tension_range_kN": [45.0, 0.0]}, "tension_range_kN"),
        ({"tension_range_kN": [-1.0, 10.0]}, "tension_range_kN"),
        ({"n_modes": 0}, "n_modes"),
        ({"name": ""}, "name"),
        ({"discrepancy": {"frequency_rel_std": -0.1}}, "discrepancy.frequency_rel_std"),
        ({"calibration": {"free_parameters": {"c9": {}}}}, "calibration.free_parameters.c9"),
        ({"calibration": {"loss": "l7"}}, "calibration.loss"),
        ({"calibration": {"boundary_effects": ["ln_kn_scale", "c1"]}},
         "calibration.boundary_effects"),
        ({"calibration": {"boundary_effects": ["ln_kn_scale", "ln_kn_scale"]}},
         "calibration.boundary_effects"),
        ({"calibration": {"boundary_effects": "ln_kn_scale"}}, "calibration.boundary_effects"),
        ({"calibration": {"free_parameters": {"c1": {"bounds": [5, 1]}}}},
         "calibration.free_parameters.c1.bounds"),
        ({"posterior": {"samples": "x.npz"}}, "posterior.samples"),
    ])
    def test_bad_fields_name_field_and_file(self, tmp_path, changes, field):
        path = write(tmp_path, variant(**changes))
        with pytest.raises(ConfigError) as info:
            load_config(path)
        message = str(info.value)
        assert field in message and str(path) in message

    def test_invalid_yaml(self, tmp_path):
        with pytest.raises(ConfigError, match=r"bolt\.yaml: invalid YAML at line"):
            load_config(write(tmp_path, "name: [unclosed\n"))

    def test_not_a_mapping(self, tmp_path):
        with pytest.raises(ConfigError, match="must be a YAML mapping"):
            load_config(write(tmp_path, "- 1\n- 2\n"))

    def test_missing_file_and_unknown_bolt(self, tmp_path):
        with pytest.raises(ConfigError, match="not found"):
            load_config(tmp_path / "nope.yaml")
        with pytest.raises(ConfigError, match="unknown bolt 'M99'"):
            load_config("M99")

    def test_relative_paths_resolve_beside_the_config(self, tmp_path):
        cfg = load_config(write(tmp_path, VALID))
        assert cfg.resolve("training/x.csv") == tmp_path / "training" / "x.csv"
        assert cfg.resolve(os.path.abspath("/abs/x.csv")) == Path("/abs/x.csv")


class TestReplaceParameters:
    def test_replaces_and_validates(self):
        cfg = parse_config(VALID)
        new = cfg.replace_parameters(c1=3e5, cbar_u=2e-3)
        assert new.boundary.c1 == 3e5 and new.damping.cbar_u == 2e-3
        assert cfg.boundary.c1 == 2e5  # frozen original untouched
        assert new.parameters()["c2"] == 0.35

    def test_rejects_unknown_and_negative(self):
        cfg = parse_config(VALID)
        with pytest.raises(ConfigError, match="unknown model parameter 'c7'"):
            cfg.replace_parameters(c7=1.0)
        with pytest.raises(ConfigError, match="damping.d_e"):
            cfg.replace_parameters(d_e=-1.0)


def population_section(d=3, m=8):
    """A valid population section for modes 1..d-1 plus damping (d axes, m tensions)."""
    import numpy as np

    a = np.diag(np.arange(1.0, d + 1)) * 1e-4
    cov = np.repeat(a[None] + 2e-5, m, axis=0)
    return {"n_bolts": 6, "modes": list(range(1, d)),
            "observables": [f"ln_f{k}" for k in range(1, d)] + ["ln_zeta1"],
            "tension_kN": np.geomspace(0.5, 45, m).round(3).tolist(),
            "between_bolt_cov": cov.tolist(), "mean_cov": (0.1 * cov).tolist(),
            "tap_std": [5e-4] * (d - 1) + [0.1], "default_between_bolt": False,
            "method": "test"}


def with_factors(sec):
    """The section plus a factor form that reproduces its covariances (q = d)."""
    import numpy as np

    between, mean = np.array(sec["between_bolt_cov"]), np.array(sec["mean_cov"])
    eye = np.eye(between.shape[1])
    return dict(sec, random_effects=[f"e{i}" for i in range(between.shape[1])],
                random_effects_design=np.linalg.cholesky(between).tolist(),
                random_effects_cov=eye.tolist(),
                mean_parameters=[f"c{i}" for i in range(between.shape[1])],
                mean_design=np.linalg.cholesky(mean).tolist(), mean_parameter_cov=eye.tolist(),
                tap_persistent_share=[0.5] * between.shape[1])


class TestPopulation:
    def test_round_trip_and_accessors(self, tmp_path):
        import numpy as np

        cfg = load_config(write(tmp_path, dict(VALID, population=population_section())))
        pop = cfg.population
        assert pop.observable_modes == (1, 2) and pop.has_damping and pop.n_bolts == 6
        again = load_config(dump_config(cfg, tmp_path / "copy.yaml"))
        assert again == cfg and again.population == pop
        between, mean = pop.covariance_at(pop.tension_N[3])
        np.testing.assert_allclose(between, pop.between_bolt_cov[3])
        np.testing.assert_allclose(mean, pop.mean_cov[3])
        # linear in tension between grid points, clamped beyond the ends
        mid = 0.5 * (pop.tension_N[2] + pop.tension_N[3])
        b_mid, _ = pop.covariance_at(mid)
        np.testing.assert_allclose(b_mid, 0.5 * (pop.between_bolt_cov[2]
                                                 + pop.between_bolt_cov[3]))
        b_lo, _ = pop.covariance_at(0.0)
        np.testing.assert_allclose(b_lo, pop.between_bolt_cov[0])
        assert pop.covariance_at(np.array([1e3, 2e3]))[0].shape == (2, 3, 3)
        np.testing.assert_allclose(pop.tap_cov, np.diag(np.array(pop.tap_std) ** 2))

    def test_old_configs_have_none(self, tmp_path):
        assert load_config(write(tmp_path, VALID)).population is None

    @pytest.mark.parametrize("change, field", [
        ({"n_bolts": 0}, "population.n_bolts"),
        ({"modes": [2, 3]}, "population.modes"),
        ({"modes": [1, 2, 3, 4]}, "population.modes"),
        ({"observables": ["ln_f2", "ln_f1", "ln_zeta1"]}, "population.observables"),
        ({"tension_kN": [1, 2, 3]}, "population.tension_kN"),
        ({"between_bolt_cov": [[[1.0]]]}, "population.between_bolt_cov"),
        ({"mean_cov": "x"}, "population.mean_cov"),
        ({"tap_std": [1e-3, -1.0, 0.1]}, "population.tap_std"),
        ({"default_between_bolt": "no"}, "population.default_between_bolt"),
        ({"colour": 1}, "population.colour"),
        ({"tap_std": KeyError}, "population.tap_std"),
    ])
    def test_bad_fields_name_field_and_file(self, tmp_path, change, field):
        sec = population_section()
        for k, v in change.items():
            if v is KeyError:
                del sec[k]
            else:
                sec[k] = v
        data = dict(VALID, population=sec, n_modes=3)
        path = write(tmp_path, data)
        with pytest.raises(ConfigError) as info:
            load_config(path)
        assert field in str(info.value) and str(path) in str(info.value)

    def test_not_positive_semidefinite(self, tmp_path):
        sec = population_section()
        sec["between_bolt_cov"][4][0][1] = sec["between_bolt_cov"][4][1][0] = 1.0
        path = write(tmp_path, dict(VALID, population=sec))
        with pytest.raises(ConfigError, match=r"population\.between_bolt_cov' is not "
                                              r"positive semi-definite at"):
            load_config(path)

    def test_asymmetric(self, tmp_path):
        sec = population_section()
        sec["mean_cov"][0][0][1] = 3e-6
        with pytest.raises(ConfigError, match=r"population\.mean_cov' must be symmetric"):
            load_config(write(tmp_path, dict(VALID, population=sec)))

    def test_factor_form_round_trip(self, tmp_path):
        import numpy as np

        sec = with_factors(population_section())
        cfg = load_config(write(tmp_path, dict(VALID, population=sec)))
        pop = cfg.population
        assert pop.has_factors and pop.random_effects == ("e0", "e1", "e2")
        again = load_config(dump_config(cfg, tmp_path / "copy.yaml"))
        assert again.population == pop
        design, cov = pop.persistent_factors(pop.tension_N[[2, 5]])
        np.testing.assert_allclose(design @ cov @ np.swapaxes(design, 1, 2),
                                   (pop.between_bolt_cov + pop.mean_cov)[[2, 5]], rtol=1e-12)
        np.testing.assert_array_equal(pop.tap_persistent_share, 0.5)
        # An old section without the factors still loads, and says so.
        old = load_config(write(tmp_path, dict(VALID, population=population_section())))
        assert not old.population.has_factors
        with pytest.raises(ConfigError, match="no factor form"):
            old.population.persistent_factors([1e3])

    @pytest.mark.parametrize("change, match", [
        ({"random_effects_cov": [[2.0, 0, 0], [0, 1, 0], [0, 0, 1]]},
         r"random_effects_design' and 'random_effects_cov' do not reproduce"),
        ({"random_effects_cov": [[1.0, 0], [0, 1]]}, r"random_effects_cov' must have shape"),
        ({"mean_design": [[[1.0]]]}, r"mean_design' must have shape"),
        ({"mean_parameter_cov": [[1.0, 2, 0], [2, 1, 0], [0, 0, 1]]},
         r"mean_parameter_cov' is not positive semi-definite"),
        ({"random_effects": ["a", "a", "b"]}, r"random_effects' must be a list of distinct"),
        ({"tap_persistent_share": [0.5, 1.5, 0.0]}, r"tap_persistent_share' must hold 3"),
    ])
    def test_bad_factor_form(self, tmp_path, change, match):
        sec = dict(with_factors(population_section()), **change)
        with pytest.raises(ConfigError, match=match):
            load_config(write(tmp_path, dict(VALID, population=sec)))

    def test_higher_mode_gate_round_trip(self, tmp_path):
        from estimator.inference.likelihood import higher_modes_validated
        from estimator.model.bolt import BoltModel

        cfg = load_config(write(tmp_path, dict(VALID, population=dict(
            population_section(), higher_modes_from_kN=6.5))))
        assert cfg.population.higher_modes_from_kN == 6.5
        again = load_config(dump_config(cfg, tmp_path / "copy.yaml"))
        assert again == cfg
        bolt = BoltModel(cfg)
        assert not higher_modes_validated(bolt, 6.4e3) and higher_modes_validated(bolt, 6.5e3)
        plain = load_config(write(tmp_path, dict(VALID, population=population_section())))
        assert plain.population.higher_modes_from_kN is None
        assert higher_modes_validated(BoltModel(plain), 0.0)

    def test_higher_modes_join_on_the_lower_end_of_mode_1(self, tmp_path):
        # The higher modes join only when mode 1's whole 90 % interval lies at or above the
        # gate: a median above it is not enough (docs/population.md, "Session 8").
        from types import SimpleNamespace

        from estimator.inference.likelihood import higher_modes_join
        from estimator.model.bolt import BoltModel

        cfg = load_config(write(tmp_path, dict(VALID, population=dict(
            population_section(), higher_modes_from_kN=2.0))))
        bolt = BoltModel(cfg)

        def post(low_kN, median_kN, high_kN):
            return SimpleNamespace(ci90_N=(low_kN * 1e3, high_kN * 1e3),
                                   median_N=median_kN * 1e3)

        assert not higher_modes_join(bolt, post(1.5, 2.5, 3.5))
        assert higher_modes_join(bolt, post(2.0, 2.5, 3.5))
        assert not higher_modes_join(bolt, post(0.5, 1.0, 1.5))
        plain = load_config(write(tmp_path, dict(VALID, population=population_section())))
        assert higher_modes_join(BoltModel(plain), post(0.0, 0.1, 0.2))

    @pytest.mark.parametrize("value", [-1.0, "x", True, float("inf")])
    def test_bad_higher_mode_gate(self, tmp_path, value):
        sec = dict(population_section(), higher_modes_from_kN=value)
        with pytest.raises(ConfigError, match=r"higher_modes_from_kN' must be a tension"):
            load_config(write(tmp_path, dict(VALID, population=sec)))

    def test_factor_form_needs_all_three_keys(self, tmp_path):
        sec = with_factors(population_section())
        del sec["mean_parameter_cov"]
        with pytest.raises(ConfigError, match=r"mean_parameter_cov' is missing"):
            load_config(write(tmp_path, dict(VALID, population=sec)))



class TestScaled:
    """BoltConfig.scaled: one bolt of a type, its properties multiplied by factors."""

    def test_factors_multiply_geometry_material_and_coefficients(self):
        from estimator.model.config import load_config

        base = load_config("M12x260")
        out = base.scaled({"length_m": 1.01, "density_kg_m3": 0.98, "c3": 2.0, "d_e": 0.5})
        assert out.geometry.length_m == pytest.approx(1.01 * base.geometry.length_m)
        assert out.geometry.diameter_m == base.geometry.diameter_m
        assert out.material.density_kg_m3 == pytest.approx(0.98 * base.material.density_kg_m3)
        assert out.parameters()["c3"] == pytest.approx(2.0 * base.parameters()["c3"])
        assert out.parameters()["d_e"] == pytest.approx(0.5 * base.parameters()["d_e"])
        assert out.parameters()["c1"] == base.parameters()["c1"]
        assert base.scaled({}) == base

    def test_zero_coefficient_stays_zero_and_bad_factor_is_an_error(self):
        from estimator.exceptions import ConfigError
        from estimator.model.config import load_config

        base = load_config("M12x260")
        assert base.parameters()["d_i"] == 0.0
        assert base.scaled({"d_i": 3.0}).parameters()["d_i"] == 0.0
        with pytest.raises(ConfigError, match="c1"):
            base.scaled({"c1": -1.0})
