"""Paper Section 5, apart from the estimation pipeline: coupled contact chains, Eqs. (24)-(30).

The model explains why a bolt's boundary behaves linearly; no estimation stage uses it.

- :mod:`estimator.contact.chains` -- the chain model, its simulation and the Eq. (28)-(29) fit
- :mod:`estimator.contact.backbone` -- the exact small-amplitude limit of k1 and k3
"""
