"""Stage 3, inference: from identified modes to the tension with its uncertainty.

- :mod:`estimator.inference.likelihood` -- the one likelihood both use: log observables,
  full covariance (identification + population), Student-t, mode gating, model check
- :mod:`estimator.inference.inversion` -- one signal: grid and emcee posteriors over tension
- :mod:`estimator.inference.tracking` -- a tightening sequence: UKF filter and RTS smoother
  with the bolt's persistent offset as a state, and an innovation (NIS) check per step
"""
