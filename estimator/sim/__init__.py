"""Synthetic worlds for tests and benchmarks: taps with known truth, and coverage harnesses.

Nothing in the estimation pipeline imports this package. Everything it makes is SYNTHETIC.

- :mod:`estimator.sim.taps` -- synthetic tap recordings from the forward model
- :mod:`estimator.sim.coverage` -- simulation-based coverage checks of inversion and tracking
"""
