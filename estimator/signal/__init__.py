"""Stage 2, the signal: a recording's bending modes (frequency and damping, with stds).

- :mod:`estimator.signal.recording` -- reading WAV, CSV and UFF recordings (and writing WAV)
- :mod:`estimator.signal.hits` -- finding the hammer hits in a record
- :mod:`estimator.signal.modal` -- modal identification (half-power, ESPRIT, matrix pencil)
- :mod:`estimator.signal.crb` -- the Cramér-Rao bound of damped sinusoids in white noise
"""
