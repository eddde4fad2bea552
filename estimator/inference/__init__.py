"""Stage 3, inference: from identified modes to the tension with its uncertainty.

- :mod:`estimator.inference.inversion` -- one signal: grid and emcee posteriors over tension
- :mod:`estimator.inference.tracking` -- a tightening sequence: UKF filter and RTS smoother
"""
