"""Compatibility alias of :mod:`estimator.model.beam`, the import path the README documents.

``import estimator.beam`` gives the very same module object as ``estimator.model.beam``.
"""

import sys

from estimator.model import beam as _module

sys.modules[__name__] = _module
