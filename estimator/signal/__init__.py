"""Stage 2, the signal: a recording's bending modes (frequency and damping, with stds).

- :mod:`estimator.signal.recording` -- reading WAV, FLAC/OGG/MP3, CSV and UFF recordings (and
  writing WAV)
- :mod:`estimator.signal.formats` -- audio files through libsndfile (FLAC, OGG, MP3; lossy flag)
- :mod:`estimator.signal.stream` -- long records block by block: only the hit windows are read
- :mod:`estimator.signal.noise` -- structured noise: mains hum and coloured (1/f) noise
- :mod:`estimator.signal.hits` -- finding the hammer hits in a record (clipping, no pre-trigger)
- :mod:`estimator.signal.restrike` -- impacts in the response alone (a linear predictor's spikes)
- :mod:`estimator.signal.band` -- a mode's decimated complex band: exact model, fit, bound
- :mod:`estimator.signal.modal` -- modal identification (half-power, ESPRIT, matrix pencil)
- :mod:`estimator.signal.crb` -- the Cramér-Rao bound of damped sinusoids in white noise
"""
