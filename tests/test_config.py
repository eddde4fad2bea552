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

    @pytest.mark.parametrize("name, length, caption", [
        ("M12x260", 0.2535, dict(c1=2e5, c2=0.35, c3=20.0, c4=0.8, cbar_u=1.2e-3,
                                 cbar_theta=1.2e-3, d_e=5e-3)),
        ("M12x140", 0.127, dict(c1=2e5, c2=0.3, c3=20.0, c4=0.6, cbar_u=0.6e-3,
                                cbar_theta=3.6e-3, d_e=8e-10)),
    ])
    def test_calibrated_on_synthetic_data_from_the_captions(self, name, length, caption):
        import numpy as np

        from estimator.model.bolt import BoltModel

        cfg = load_config(name)
        assert cfg.geometry.length_m == length and cfg.geometry.diameter_m == 0.012
        assert cfg.material.youngs_modulus_pa == 207e9
        assert cfg.tension_range_kN == (0.0, 45.0)
        assert cfg.synthetic and cfg.calibration["training_data"] == f"training/{name}.csv"
        assert cfg.posterior["converged"] is True
        # The calibrated model reproduces the caption model that generated the training
        # data: f within 3 sigma_f of the 0.1 % scatter, zeta within 20 %.
        tension = np.linspace(2e3, 40e3, 12)
        fitted = BoltModel(cfg).modes(tension, 1)
        truth = BoltModel(cfg.replace_parameters(**caption)).modes(tension, 1)
        assert np.max(np.abs(fitted.frequency_hz / truth.frequency_hz - 1)) < 3e-3
        assert np.max(np.abs(np.log(fitted.damping_ratio / truth.damping_ratio))) < 0.2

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
