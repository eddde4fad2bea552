"""Test-only stand-ins for the bolt model (never shipped as the real thing)."""

from __future__ import annotations

import numpy as np

RANGE_N = (0.0, 45e3)


class FakeBolt:
    """Analytic stand-in for BoltModel: f_m = f0 m^2 sqrt(1 + N/(N0 m^2)), zeta falls with N.

    Test-only; implements the methods the inversion uses (surrogate().evaluate,
    model_uncertainty, tension_range_N).
    """

    def __init__(self, f0=400.0, n0=60e3, zeta0=0.004, n1=20e3, rel=1e-3, lnstd=0.1,
                 tension_range_N=RANGE_N, n_modes=3):
        self.f0, self.n0, self.zeta0, self.n1 = f0, n0, zeta0, n1
        self.rel, self.lnstd = rel, lnstd
        self.tension_range_N = tension_range_N
        self.n_modes = n_modes

    def frequency_hz(self, tension_N, mode=1):
        n = np.asarray(tension_N, dtype=float)
        return self.f0 * mode ** 2 * np.sqrt(1 + n / (self.n0 * mode ** 2))

    def dfrequency_dtension(self, tension_N, mode=1):
        n = np.asarray(tension_N, dtype=float)
        return self.f0 * mode ** 2 / (2 * self.n0 * mode ** 2) / np.sqrt(
            1 + n / (self.n0 * mode ** 2))

    def damping_ratio(self, tension_N, mode=1):
        n = np.asarray(tension_N, dtype=float)
        return self.zeta0 / mode / (1 + n / self.n1)

    def evaluate(self, tension_N):
        n = np.atleast_1d(np.asarray(tension_N, dtype=float))
        m = np.arange(1, self.n_modes + 1)[:, None]
        return self.frequency_hz(n[None, :], m), self.damping_ratio(n[None, :], m)

    def surrogate(self, n_modes=None):
        return self

    def model_uncertainty(self, tension_N, mode=1):
        n = np.asarray(tension_N, dtype=float)
        return np.full(n.shape, self.rel), np.full(n.shape, self.lnstd)
