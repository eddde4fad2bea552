"""Tests of estimator.contact.model: parameters, Eqs. (24)-(26) matrices, equilibrium, modes."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.contact.model import (
    DEFAULT_COUPLING_N_PER_M,
    ChainParameters,
    as_mass_index,
    chain_system,
    coupling_matrix,
    equation_24_residual,
    first_mode_mass,
    linear_modes,
    static_equilibrium,
)
from estimator.exceptions import ModelError

STATIC_RESIDUAL_TOL_N = 1e-8      # Newton solution of Eq. (24) at rest


def _params(preset="fig7", k=DEFAULT_COUPLING_N_PER_M, **kw):
    return ChainParameters.preset(preset, coupling_stiffness_N_per_m=float(k), **kw)


class TestCouplingMatrix:
    def test_one_chain_is_path_laplacian(self):
        k = 123.0
        expected = k * np.array([[1, -1, 0], [-1, 2, -1], [0, -1, 1]])
        np.testing.assert_array_equal(coupling_matrix(1, k), expected)

    def test_grid_laplacian_matches_eq25_pattern(self):
        k = 2.0
        K = coupling_matrix(3, k)
        # Eq. (25): diagonal 2k 3k 2k | 3k 4k 3k | 2k 3k 2k, rows sum to zero.
        np.testing.assert_array_equal(np.diag(K) / k, [2, 3, 2, 3, 4, 3, 2, 3, 2])
        np.testing.assert_allclose(K.sum(axis=1), 0.0, atol=1e-12)
        assert K[0, 3] == -k and K[0, 2] == 0 and K[3, 6] == -k and K[1, 4] == -k
        np.testing.assert_array_equal(K, K.T)

    def test_bad_arguments(self):
        with pytest.raises(ModelError, match="n_chains"):
            coupling_matrix(0, 1.0)
        with pytest.raises(ModelError, match="coupling_stiffness_N_per_m"):
            coupling_matrix(1, -1.0)


class TestChainSystem:
    def test_eq26_layout(self):
        s = chain_system(2, ChainParameters())
        np.testing.assert_array_equal(np.diag(s.damping), [0.5, 0, 0, 0.5, 0, 0])
        np.testing.assert_array_equal(np.diag(s.contact), [1000, 0, 0, 1000, 0, 0])
        np.testing.assert_array_equal(s.cubic, [1000, 0, 0, 1000, 0, 0])
        np.testing.assert_array_equal(s.load, [0, 0, 100, 0, 0, 400])

    def test_too_many_chains(self):
        with pytest.raises(ModelError, match="n_chains"):
            chain_system(5, ChainParameters())

    def test_parameter_validation(self):
        with pytest.raises(ModelError, match="mass_kg"):
            ChainParameters(mass_kg=0.0)
        with pytest.raises(ModelError, match="damping_N_s_per_m"):
            ChainParameters(damping_N_s_per_m=-1.0)
        with pytest.raises(ModelError, match="preset"):
            ChainParameters.preset("fig9")
        with pytest.raises(ModelError, match="preloads_N"):
            ChainParameters(preloads_N=(float("nan"),))


class TestImpulseScale:
    def test_scales_every_impulse(self):
        p = _params().with_impulse_scale(0.1)
        assert p.impulses_N_s == pytest.approx((5.0, 10.0, 14.0, 20.0))
        for bad in (0.0, -1.0, np.inf, np.nan, True, "0.5"):
            with pytest.raises(ModelError, match="impulse_scale"):
                _params().with_impulse_scale(bad)

    def test_impulse_for(self):
        assert _params().impulse_for(3) == 140.0
        with pytest.raises(ModelError, match="n_chains"):
            _params().impulse_for(5)


class TestAsMassIndex:
    def test_accepts_numpy_integers(self):
        assert as_mass_index(np.int64(2), 3, "m") == 2

    @pytest.mark.parametrize("bad", [3, -1, True, 1.0])
    def test_rejects(self, bad):
        with pytest.raises(ModelError, match="observed_mass"):
            as_mass_index(bad, 3, "observed_mass")


class TestStaticEquilibrium:
    @pytest.mark.parametrize("n", [1, 2, 3, 4])
    def test_solves_eq24_at_rest(self, n):
        s = chain_system(n, ChainParameters())
        x = static_equilibrium(s)
        residual = equation_24_residual(s, x, np.zeros(s.n_dof), np.zeros(s.n_dof))
        assert np.max(np.abs(residual)) < STATIC_RESIDUAL_TOL_N

    def test_one_chain_analytic(self):
        # Whole preload passes through the chain: k_c x1 + k̄ x1³ = P, x_{j+1} = x_j + P/k.
        p = ChainParameters(coupling_stiffness_N_per_m=250.0)
        x = static_equilibrium(chain_system(1, p))
        P = p.preloads_N[0]
        roots = np.roots([p.cubic_stiffness_N_per_m3, 0.0, p.contact_stiffness_N_per_m, -P])
        x1 = roots[np.abs(roots.imag) < 1e-12].real[0]
        np.testing.assert_allclose(x, [x1, x1 + P / 250.0, x1 + 2 * P / 250.0], rtol=1e-12)

    def test_unsupported_chain_has_no_equilibrium(self):
        p = ChainParameters(coupling_stiffness_N_per_m=0.0)
        with pytest.raises(ModelError, match="equilibrium"):
            static_equilibrium(chain_system(1, p))


class TestFirstModeMass:
    @pytest.mark.parametrize("n", [1, 4])
    def test_is_preloaded_end_for_captions(self, n):
        s = chain_system(n, ChainParameters())
        assert first_mode_mass(s, static_equilibrium(s)) == 2  # mass 3 of chain 1

    def test_matches_mode_shape(self):
        s = chain_system(1, ChainParameters(coupling_stiffness_N_per_m=100.0))
        x = static_equilibrium(s)
        _, modes = linear_modes(s, x)
        # Soft coupling: mass 1 barely moves in the first mode, mass 3 most.
        assert abs(modes[0, 0]) < 0.1 * abs(modes[2, 0])
        assert first_mode_mass(s, x) == 2

    def test_modes_are_mass_normalised(self):
        s = chain_system(2, ChainParameters(mass_kg=2.0))
        _, modes = linear_modes(s, static_equilibrium(s))
        np.testing.assert_allclose(modes.T @ s.mass @ modes, np.eye(s.n_dof), atol=1e-12)
