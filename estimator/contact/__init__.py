"""Paper Section 5, apart from the estimation pipeline: coupled contact chains, Eqs. (24)-(30).

The model explains why a bolt's boundary behaves linearly; no estimation stage uses it.
In the order the computation flows:

- :mod:`estimator.contact.model` -- parameters (the captions of Figs. 7 and 8), the chain
  system of Eqs. (24)-(26), its static equilibrium and linear modes
- :mod:`estimator.contact.integrator` -- batched DOP853 integration of Eq. (24)-type systems
  (scipy's ``solve_ivp`` algorithm, several systems per step)
- :mod:`estimator.contact.simulation` -- time integration of Eq. (24) after the impulse,
  energy, spectra (Fig. 7a), and an oscillator with a known correction force
- :mod:`estimator.contact.reduction` -- the one-degree-of-freedom reduction of Eqs. (27)-(28)
  (band windows, correction force) and the least-squares fit of Eqs. (29)-(30)
- :mod:`estimator.contact.table` -- Table 1: one chain count (:func:`analyse_chain`), the
  table (:func:`chain_table`) and its sweep over the coupling stiffness
  (:func:`coupling_sweep`)
- :mod:`estimator.contact.backbone` -- the exact small-amplitude limit of k1 and k3
- :mod:`estimator.contact.figures` -- Figs. 7a, 7b and 8, and k3 against the coupling

``bolt-model chains`` runs it from the command line; the measured tables and findings are in
``docs/section5.md`` (written by ``scripts/make_section5_docs.py``).
"""

from estimator.contact.backbone import small_amplitude_limit, small_amplitude_table
from estimator.contact.figures import write_chain_figures, write_coupling_figure
from estimator.contact.model import ChainParameters, chain_system
from estimator.contact.simulation import simulate_chain
from estimator.contact.table import analyse_chain, chain_table, coupling_sweep

__all__ = [
    "ChainParameters",
    "chain_system",
    "simulate_chain",
    "analyse_chain",
    "chain_table",
    "coupling_sweep",
    "small_amplitude_limit",
    "small_amplitude_table",
    "write_chain_figures",
    "write_coupling_figure",
]
