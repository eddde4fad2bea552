"""bolt-tension: estimate bolt preload from tap-test vibration recordings.

The package is organised one module per concept:

- :mod:`estimator.beam` -- the nondimensional pre-stressed beam, paper Eqs. (1)-(19)
- :mod:`estimator.config` -- bolt-type YAML configs and their validation
- :mod:`estimator.bolt` -- the dimensional bolt, Eqs. (6), (20), (21), (23)
- :mod:`estimator.surrogate` -- tabulated f(N), zeta(N) for fast inversion
- :mod:`estimator.signals`, :mod:`estimator.hits`, :mod:`estimator.modal` -- recordings to modes
- :mod:`estimator.inversion`, :mod:`estimator.tracking` -- modes to tension
- :mod:`estimator.chains` -- the contact-chain model of Section 5

Importing the package has no side effects; submodules load on first use.
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["load_bolt", "__version__"]


def load_bolt(name_or_path):
    """Load a bolt model by shipped name (``"M12x260"``) or by config path.

    See :func:`estimator.bolt.load_bolt`.
    """
    from .bolt import load_bolt as _load_bolt

    return _load_bolt(name_or_path)
