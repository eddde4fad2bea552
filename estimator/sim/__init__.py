"""Synthetic worlds for tests and benchmarks: taps with known truth, and coverage harnesses.

Nothing in the estimation pipeline imports this package. Everything it makes is SYNTHETIC.

- :mod:`estimator.sim.taps` -- synthetic tap recordings from the forward model
- :mod:`estimator.sim.hostile` -- field-like records: clipping, no pre-trigger, hum, pink
  noise, drift, low SNR, each with its Cramér-Rao bound
- :mod:`estimator.sim.coverage` -- simulation-based coverage checks of inversion and tracking
- :mod:`estimator.sim.bolt_sequences` -- tightening sequences of single bolts of a population
- :mod:`estimator.sim.worlds` -- validation worlds: populations made under structures the
  estimator does not assume
"""
