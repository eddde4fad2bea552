"""Tests of estimator.signal.crb: the exact Cramér–Rao bound of damped sinusoids."""

import numpy as np
import pytest

from estimator.exceptions import ArgumentError, IdentificationError
from estimator.signal import crb, modal

CLOSED_FORM_RTOL = 0.01   # exact bound (with damping as a nuisance) vs large-N closed form
JACOBIAN_RTOL = 1e-5      # analytic vs finite-difference Jacobian
MC_RATIO_RANGE = (0.8, 1.3)  # Monte Carlo RMS of the ML estimate over the bound


class TestCramerRaoBound:
    @pytest.mark.parametrize("n, fs, f", [(2000, 10_000.0, 1234.5), (4800, 48_000.0, 3000.0)])
    def test_undamped_matches_closed_form(self, n, fs, f):
        b = crb.cramer_rao_bound(n, fs, f, 0.0, 2.0, 0.1, phase_rad=0.7)
        ref = crb.undamped_frequency_crb_hz(n, fs, 2.0, 0.1)
        assert b.frequency_std_hz[0] == pytest.approx(ref, rel=CLOSED_FORM_RTOL)

    def test_scales_with_noise(self):
        b1 = crb.cramer_rao_bound(1000, 8000.0, 700.0, 1e-3, 1.0, 0.01)
        b2 = crb.cramer_rao_bound(1000, 8000.0, 700.0, 1e-3, 1.0, 0.02)
        np.testing.assert_allclose(b2.frequency_std_hz, 2 * b1.frequency_std_hz, rtol=1e-9)
        np.testing.assert_allclose(b2.damping_ratio_std, 2 * b1.damping_ratio_std, rtol=1e-9)

    def test_heavier_damping_loosens_frequency_bound(self):
        light = crb.cramer_rao_bound(4000, 8000.0, 700.0, 1e-4, 1.0, 0.01)
        heavy = crb.cramer_rao_bound(4000, 8000.0, 700.0, 5e-3, 1.0, 0.01)
        assert heavy.frequency_std_hz[0] > 3 * light.frequency_std_hz[0]

    def test_two_components_and_outputs(self):
        b = crb.cramer_rao_bound(3000, 8000.0, [700.0, 710.0], [1e-3, 1e-3], [1.0, 0.5], 0.01)
        assert b.frequency_std_hz.shape == (2,)
        assert b.covariance.shape == (8, 8)
        # The weaker component is the less certain one.
        assert b.frequency_std_hz[1] > b.frequency_std_hz[0]
        assert list(b.to_pandas().columns)[:2] == ["frequency_std_hz", "damping_ratio_std"]
        assert len(b.to_dict()["frequency_std_hz"]) == 2

    def test_monte_carlo_of_ml_estimate_reaches_bound(self):
        rng = np.random.default_rng(11)
        fs, n, f, z, sigma = 8000.0, 1600, 900.0, 2e-3, 0.02
        b = crb.cramer_rao_bound(n, fs, f, z, 1.0, sigma)
        ef, ez = [], []
        for _ in range(80):
            x = crb.damped_sinusoids(n, fs, f, z, 1.0, rng.uniform(-np.pi, np.pi))
            modes = modal.identify_segment(x + rng.normal(0, sigma, n), fs, sigma,
                                           method="esprit")
            m = min(modes, key=lambda q: abs(q.frequency_hz - f))
            ef.append(m.frequency_hz - f)
            ez.append(m.damping_ratio - z)
        rf = np.sqrt(np.mean(np.square(ef))) / b.frequency_std_hz[0]
        rz = np.sqrt(np.mean(np.square(ez))) / b.damping_ratio_std[0]
        assert MC_RATIO_RANGE[0] < rf < MC_RATIO_RANGE[1]
        assert MC_RATIO_RANGE[0] < rz < MC_RATIO_RANGE[1]

    @pytest.mark.parametrize("kwargs, match", [
        ({"noise_std": 0.0}, "noise_std"),
        ({"damping_ratio": 1.0}, "damping_ratio"),
        ({"frequency_hz": -5.0}, "frequency_hz"),
        ({"frequency_hz": [700.0, 800.0], "damping_ratio": [1e-3, 1e-3, 1e-3]}, "matching"),
        ({"frequency_hz": [700.0, 700.0], "damping_ratio": [1e-3, 1e-3],
          "amplitude": [1.0, 1.0], "phase_rad": [0.0, 0.0]}, "singular"),
    ])
    def test_invalid(self, kwargs, match):
        args = {"n_samples": 500, "fs_hz": 8000.0, "frequency_hz": 700.0,
                "damping_ratio": 1e-3, "amplitude": 1.0, "noise_std": 0.01}
        args.update(kwargs)
        with pytest.raises(ValueError, match=match):
            crb.cramer_rao_bound(**args)


class TestJacobian:
    def test_matches_finite_differences(self):
        n, fs = 400, 8000.0
        theta = np.array([1.3, 0.4, 700.0, 3e-3])
        jac = crb.damped_sinusoids_jacobian(n, fs, theta[2], theta[3], theta[0], theta[1])
        steps = np.array([1e-6, 1e-6, 1e-5, 1e-8])
        for i, h in enumerate(steps):
            tp, tm = theta.copy(), theta.copy()
            tp[i] += h
            tm[i] -= h
            fd = (crb.damped_sinusoids(n, fs, tp[2], tp[3], tp[0], tp[1])
                  - crb.damped_sinusoids(n, fs, tm[2], tm[3], tm[0], tm[1])) / (2 * h)
            np.testing.assert_allclose(jac[:, i], fd, rtol=JACOBIAN_RTOL,
                                       atol=JACOBIAN_RTOL * np.max(np.abs(fd)))


class TestUndampedClosedForm:
    def test_value(self):
        # var f = 24 sigma^2 fs^2 / ((2 pi)^2 A^2 N (N^2 - 1))
        v = crb.undamped_frequency_crb_hz(100, 1000.0, 1.0, 0.1) ** 2
        assert v == pytest.approx(24 * 0.01 * 1e6 / ((2 * np.pi) ** 2 * 100 * 9999), rel=1e-12)

    def test_invalid(self):
        with pytest.raises(ValueError, match="amplitude"):
            crb.undamped_frequency_crb_hz(100, 1000.0, 0.0, 0.1)


class TestNuisanceLines:
    """Hum lines fitted beside a mode: a line far from it costs nothing, one on it ~1.2x."""

    FS, F, Z, A, SIGMA = 48_000.0, 800.0, 1.8e-3, 0.5, 1.6e-3

    def _bounds(self, lines):
        n = int(8 / (2 * np.pi * self.F * self.Z) * self.FS)
        plain = crb.cramer_rao_bound(n, self.FS, self.F, self.Z, self.A, self.SIGMA, 0.3)
        with_lines = crb.cramer_rao_bound(n, self.FS, self.F, self.Z, self.A, self.SIGMA, 0.3,
                                          nuisance_frequencies_hz=lines)
        return (with_lines.frequency_std_hz[0] / plain.frequency_std_hz[0],
                with_lines.damping_ratio_std[0] / plain.damping_ratio_std[0])

    def test_far_line_costs_nothing(self):
        rf, rz = self._bounds([750.0, 850.0])
        assert rf == pytest.approx(1.0, abs=1e-3) and rz == pytest.approx(1.0, abs=1e-3)

    def test_line_on_the_mode(self):
        rf, rz = self._bounds([800.0])
        assert rf == pytest.approx(1.22, abs=0.02) and rz == pytest.approx(1.22, abs=0.02)

    def test_line_basis_is_orthonormal(self):
        q = crb.line_basis(4800, self.FS, [50.0, 100.0])
        assert q.shape == (4800, 4)
        np.testing.assert_allclose(q.T @ q, np.eye(4), atol=1e-10)
        assert crb.line_basis(10, self.FS, []).shape == (10, 0)


class TestErrorClasses:
    """Invalid components are an ArgumentError, a singular Fisher information an
    IdentificationError; both are ValueErrors, which the modal fit's fallbacks catch."""

    ARGS = {"n_samples": 500, "fs_hz": 8000.0, "frequency_hz": 700.0, "damping_ratio": 1e-3,
            "amplitude": 1.0, "noise_std": 0.01}

    @pytest.mark.parametrize("kwargs, match", [
        ({"frequency_hz": [700.0, 800.0], "damping_ratio": [1e-3, 1e-3, 1e-3]},
         "must have matching lengths"),
        ({"frequency_hz": [[700.0], [800.0]]}, "scalar or a 1-D array"),
        ({"frequency_hz": 0.0}, "frequency_hz must be > 0"),
        ({"damping_ratio": 1.0}, "must be < 1"),
    ])
    def test_invalid_component_is_argument_error(self, kwargs, match):
        with pytest.raises(ArgumentError, match=match):
            crb.cramer_rao_bound(**{**self.ARGS, **kwargs})
        with pytest.raises(ArgumentError, match=match):
            crb.damped_sinusoids_jacobian(*(({**self.ARGS, **kwargs}[k]) for k in (
                "n_samples", "fs_hz", "frequency_hz", "damping_ratio", "amplitude")))

    def test_zero_amplitude_is_identification_error(self):
        with pytest.raises(IdentificationError, match=r"singular \(zero amplitude\?\)"):
            crb.cramer_rao_bound(**{**self.ARGS, "amplitude": 0.0})
        jac = np.zeros((100, 4))
        jac[:, 0] = 1.0
        with pytest.raises(IdentificationError, match="zero amplitude"):
            crb.bound_from_jacobian(jac, 0.1)

    def test_identical_components_are_identification_error(self):
        with pytest.raises(IdentificationError, match="components not identifiable"):
            crb.cramer_rao_bound(**{**self.ARGS, "frequency_hz": [700.0, 700.0],
                                    "damping_ratio": [1e-3, 1e-3], "amplitude": [1.0, 1.0],
                                    "phase_rad": [0.0, 0.0]})

    def test_modal_bound_falls_back_to_infinite_std(self):
        # _crb_std's ``except ValueError`` still catches the IdentificationError: two equal
        # components get an infinite std instead of an exception.
        assert issubclass(IdentificationError, ValueError)
        assert issubclass(ArgumentError, ValueError)
        comps = [modal._Component(f=700.0, z=1e-3, a=1.0, p=0.0)] * 2
        fstd, zstd, cov = modal._crb_std(comps, 500, 8000.0, 0.01)
        assert cov is None
        assert np.all(np.isinf(fstd)) and np.all(np.isinf(zstd))
