"""Tests of estimator.contact.simulation: integration of Eq. (24), energy, spectrum."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.contact.model import ChainParameters, linear_modes
from estimator.contact.simulation import (
    ChainRun,
    mechanical_energy,
    response_spectrum,
    simulate_chain,
    simulate_chains,
    simulate_oscillator,
    simulate_oscillators,
)
from estimator.exceptions import ModelError

ENERGY_RISE_TOL = 1e-9            # allowed energy rise per sample, relative to E(0)
ENERGY_CONSERVATION_TOL = 1e-7    # relative drift of E when c = 0
SHORT_S = 20.0                    # short records for tests that do not need Table 1
ENERGY_S = 10.0                   # energy checks: 25-40 periods of the slowest mode


class TestSimulation:
    def test_impulse_is_initial_velocity(self):
        r = simulate_chain(1, duration_s=1.0, impact_mass=2)
        np.testing.assert_allclose(r.velocity_m_s[:, 0], [0, 0, 50.0])
        np.testing.assert_allclose(r.displacement_m[:, 0], r.equilibrium_m)

    @pytest.mark.slow
    def test_energy_decays_with_damping(self):
        r = simulate_chain(2, duration_s=ENERGY_S)
        e = mechanical_energy(r)
        assert np.all(np.diff(e) <= ENERGY_RISE_TOL * abs(e[0]))
        assert e[-1] < e[0] - 1.0  # lost a measurable amount of energy (J)

    @pytest.mark.slow
    def test_energy_conserved_without_damping(self):
        p = ChainParameters(damping_N_s_per_m=0.0)
        # Tight tolerances: this checks the physics, not the default (Table 1) accuracy.
        e = mechanical_energy(simulate_chain(2, p, duration_s=ENERGY_S, rtol=1e-10,
                                             atol=1e-12))
        assert np.ptp(e) <= ENERGY_CONSERVATION_TOL * abs(e[0])

    def test_spectrum_peak_at_linear_mode_for_linear_system(self):
        # Stepped exactly (linearised=True: identical to the integrated k̄ = 0 system, below).
        p = ChainParameters(cubic_stiffness_N_per_m3=0.0)
        r = simulate_chain(1, p, duration_s=SHORT_S, linearised=True)
        omega, amp = response_spectrum(r, 0)
        natural, _ = linear_modes(r.system, r.equilibrium_m)
        # The peak of mass 1's spectrum is a natural frequency, within one FFT bin.
        assert np.min(np.abs(natural - omega[np.argmax(amp)])) <= 2 * np.pi / SHORT_S

    def test_linearised_run_equals_nonlinear_run_when_linear(self):
        p = ChainParameters(cubic_stiffness_N_per_m3=0.0)
        a = simulate_chain(2, p, duration_s=10.0)
        b = simulate_chain(2, p, duration_s=10.0, linearised=True)
        np.testing.assert_allclose(b.displacement_m, a.displacement_m, atol=1e-6)
        assert b.linearised and not a.linearised

    def test_batch_keeps_order_and_kinds(self):
        # Nonlinear runs integrated together, linearised ones stepped exactly, in run order.
        runs = [ChainRun(2), ChainRun(1, linearised=True), ChainRun(1, impact_mass=0)]
        a, b, c = simulate_chains(runs, duration_s=2.0)
        assert [r.system.n_chains for r in (a, b, c)] == [2, 1, 1]
        assert (a.linearised, b.linearised, c.linearised) == (False, True, False)
        assert a.n_rhs_evaluations == c.n_rhs_evaluations > 0 == b.n_rhs_evaluations
        assert c.impact_mass == 0 and c.velocity_m_s[0, 0] == 50.0
        np.testing.assert_array_equal(b.displacement_m,
                                      simulate_chain(1, duration_s=2.0,
                                                     linearised=True).displacement_m)
        with pytest.raises(ModelError, match="at least one run"):
            simulate_chains([])
        with pytest.raises(ModelError, match="impact_mass"):
            simulate_chains([ChainRun(1), ChainRun(1, impact_mass=3)], duration_s=1.0)

    def test_first_mode_start_needs_a_velocity(self):
        with pytest.raises(ModelError, match="first_mode_velocity"):
            simulate_chain(1, ChainParameters(), first_mode_velocity=0.0, duration_s=5.0)

    def test_bad_arguments(self):
        with pytest.raises(ModelError, match="impact_mass"):
            simulate_chain(1, duration_s=1.0, impact_mass=3)
        with pytest.raises(ModelError, match="sample_interval_s"):
            simulate_chain(1, duration_s=10.0, sample_interval_s=0.5)
        with pytest.raises(ModelError, match="duration_s"):
            simulate_chain(1, duration_s=-1.0)


class TestSimulateOscillator:
    def test_linear_oscillator_rings_at_its_frequency(self):
        # m ẍ + c ẋ + (k_c + k1) x = 0: damped frequency sqrt(300 - 0.0625) rad/s.
        r = simulate_oscillator(1.0, linear_N_per_m=-700.0, duration_s=SHORT_S)
        omega, amp = response_spectrum(r, 0)
        assert omega[np.argmax(amp)] == pytest.approx(np.sqrt(300.0), abs=2 * np.pi / SHORT_S)
        assert r.velocity_m_s[0, 0] == 1.0 and r.displacement_m[0, 0] == 0.0
        assert r.system.n_dof == 1 and r.system.coupling[0, 0] == -700.0

    def test_batch_broadcasts_the_cases(self):
        one, two = simulate_oscillators([1.0, 2.0], linear_N_per_m=-700.0,
                                        cubic_N_per_m3=[0.0, 50.0], duration_s=1.0)
        assert one.velocity_m_s[0, 0] == 1.0 and two.velocity_m_s[0, 0] == 2.0
        assert one.system.coupling[0, 0] == two.system.coupling[0, 0] == -700.0
        with pytest.raises(ModelError, match="broadcast"):
            simulate_oscillators([1.0, 2.0], linear_N_per_m=[1.0, 2.0, 3.0])

    def test_bad_duration(self):
        with pytest.raises(ModelError, match="duration_s"):
            simulate_oscillator(1.0, linear_N_per_m=-700.0, duration_s=0.0)
