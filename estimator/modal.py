"""Compatibility alias of :mod:`estimator.signal.modal`, the import path the README documents.

``import estimator.modal`` gives the very same module object as ``estimator.signal.modal``.
"""

import sys

from estimator.signal import modal as _module

sys.modules[__name__] = _module
