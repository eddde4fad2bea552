"""bolt-tension: estimate bolt preload from tap-test vibration recordings.

Data flows through four stages, one subpackage each::

    model  ->  signal  ->  inference  ->  app
    f(N), zeta(N)   recording -> modes   modes -> tension   files, batches, plots
    of a bolt type  (frequency, damping)  with uncertainty   (cli, service drive it)

1. :mod:`estimator.model` -- the forward model of a bolt type: the pre-stressed beam with
   tension-dependent end springs and dampers (paper Sections 2-4), its config and surrogate.
2. :mod:`estimator.signal` -- a recording to bending modes: reading files, finding hits,
   modal identification at the Cramér-Rao bound.
3. :mod:`estimator.inference` -- modes to tension: Bayesian inversion and tracking across
   tightening steps.
4. :mod:`estimator.app` -- the pipeline that joins the stages, batches of folders, results
   tables and plots. Front ends drive it: :mod:`estimator.cli` (``estimate-tension``,
   ``bolt-model``) and :mod:`estimator.service` (``tension-server``, an HTTP API).

Apart from the pipeline, and imported by none of its stages:

- :mod:`estimator.contact` -- the contact-chain model of paper Section 5 (why the boundary
  behaves linearly);
- :mod:`estimator.sim` -- SYNTHETIC taps with known truth and coverage harnesses, for tests
  and benchmarks.

Cross-cutting helpers: :mod:`estimator.exceptions` (every error a user can trigger is a
``BoltTensionError``), :mod:`estimator.validation` (argument converters),
:mod:`estimator.atomic` (outputs written atomically, never over an input),
:mod:`estimator.plotting` (the one figure helper), :mod:`estimator.constants`.
``estimator.beam`` and ``estimator.modal`` are the documented import paths of
:mod:`estimator.model.beam` and :mod:`estimator.signal.modal`. Calibration of a bolt type is
the sibling package :mod:`calibration`. The paper's typos and the project's assumptions are
in ``docs/assumptions.md``.

Importing the package has no side effects; submodules load on first use.
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["load_bolt", "__version__"]


def load_bolt(name_or_path):
    """Load a bolt model by shipped name (``"M12x260"``) or by config path.

    Parameters
    ----------
    name_or_path : str or os.PathLike or estimator.model.config.BoltConfig
        A shipped bolt type (``"M12x260"``, ``"M12x140"``), the path of a bolt config
        (YAML), or a loaded config. Models loaded by name or path are cached per process.

    Returns
    -------
    estimator.model.bolt.BoltModel
        The bolt: frequencies (Hz) and damping ratios against tension (N).

    Raises
    ------
    ConfigError
        If the name is unknown or the config is missing or invalid.

    See Also
    --------
    estimator.model.bolt.load_bolt
    """
    from estimator.model.bolt import load_bolt as _load_bolt

    return _load_bolt(name_or_path)
