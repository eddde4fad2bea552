"""bolt-tension: estimate bolt preload from tap-test vibration recordings.

Data flows through four stages, one subpackage each:

1. :mod:`estimator.model` -- the forward model of a bolt type: the pre-stressed beam with
   tension-dependent end springs and dampers (paper Sections 2-4), its config and surrogate.
2. :mod:`estimator.signal` -- a recording to bending modes: reading files, finding hits,
   modal identification at the Cramér-Rao bound.
3. :mod:`estimator.inference` -- modes to tension: Bayesian inversion and tracking.
4. :mod:`estimator.app` -- the pipeline, batches of folders and plots, driven by
   :mod:`estimator.cli` (``estimate-tension``, ``bolt-model``).

Apart from the pipeline: :mod:`estimator.contact` (the contact-chain model of Section 5) and
:mod:`estimator.sim` (synthetic taps and coverage harnesses for tests and benchmarks).
Cross-cutting helpers: :mod:`estimator.exceptions`, :mod:`estimator.validation`,
:mod:`estimator.atomic`, :mod:`estimator.plotting`. Calibration of a bolt type is the sibling
package :mod:`calibration`.

Importing the package has no side effects; submodules load on first use.
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["load_bolt", "__version__"]


def load_bolt(name_or_path):
    """Load a bolt model by shipped name (``"M12x260"``) or by config path.

    See :func:`estimator.model.bolt.load_bolt`.
    """
    from estimator.model.bolt import load_bolt as _load_bolt

    return _load_bolt(name_or_path)
