"""Stage 1, the forward model: a bolt type's natural frequencies and damping against tension.

- :mod:`estimator.model.beam` -- the nondimensional pre-stressed beam, paper Eqs. (1)-(19)
- :mod:`estimator.model.config` -- bolt-type YAML configs and their validation
- :mod:`estimator.model.bolt` -- the dimensional bolt, Eqs. (6), (20), (21), (23)
- :mod:`estimator.model.surrogate` -- tabulated f(N), zeta(N) for fast inversion
- :mod:`estimator.model.figures` -- the paper's model figures (Figs. 2-5)
"""
