"""How well the population section's propagation reproduces a physical population's spread.

Diagnostic (docs/population.md, "Session 6"). For a shipped type at its caption coefficients,
400 SYNTHETIC bolts of the physical population (:func:`calibration.synthetic.draw_bolt`: their
own E, rho, l, d and c1..c4) are solved with the beam model, and the covariance of their
(ln f1, ln f2, ln f3) at each tension is compared with its propagation from the same
parameters' stds: tangent (J D J^T) and tangent plus the second-order (Isserlis) term of the
boundary coefficients, which is what ``calibration.population`` tabulates. Printed per tension:
the eigenvalues of the population covariance whitened by the propagated one (1 = exact; the
largest is the worst-covered direction) and the mean shift over the population std.

Run: ``python scripts/spread_propagation.py M12x260 [--bolts 400] [--seed 1]``.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

KEYS = ("length_m", "diameter_m", "youngs_modulus_pa", "density_kg_m3", "c1", "c2", "c3", "c4")
TENSION_KN = (0.6, 1.0, 1.5, 2.5, 5.0, 10.0, 25.0)
STEP = 0.02  # finite-difference step, log units


def main(argv=None) -> int:
    """Print the comparison; returns the exit code."""
    import estimator
    from calibration.synthetic import PopulationWorld, draw_bolt, nominal_config
    from estimator.model.bolt import BoltModel

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("bolt")
    p.add_argument("--bolts", type=int, default=400)
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    nominal = nominal_config(estimator.load_bolt(args.bolt).config)
    world = PopulationWorld()
    tension = np.array(TENSION_KN) * 1e3

    def obs(cfg):
        return np.log(BoltModel(cfg).modes(tension, n_modes=3).frequency_hz[:3]).T  # (n, 3)

    def at(u):
        return obs(nominal.scaled({k: float(np.exp(v)) for k, v in zip(KEYS, u, strict=True)}))

    sd = np.array([world.length_rel_std, world.diameter_rel_std, world.youngs_rel_std,
                   world.density_rel_std] + [world.boundary_log_std] * 4)
    eye = np.eye(len(KEYS)) * STEP
    jac = np.stack([(at(e) - at(-e)) / (2 * STEP) for e in eye], axis=-1)  # (n, 3, 8)
    hess = np.zeros((tension.size, 3, 4, 4))
    for a in range(4):
        for b in range(a, 4):
            ea, eb = eye[4 + a], eye[4 + b]
            hess[:, :, a, b] = hess[:, :, b, a] = (
                at(ea + eb) - at(ea - eb) - at(eb - ea) + at(-ea - eb)) / (4 * STEP**2)
    d = np.diag(sd**2)
    tangent = np.einsum("nik,kl,njl->nij", jac, d, jac)
    db = d[4:, 4:]
    second = 0.5 * np.einsum("nikl,lm,njmo,ok->nij", hess, db, hess, db)
    rng = np.random.default_rng(args.seed)
    y = np.array([obs(draw_bolt(nominal, world, rng)) for _ in range(args.bolts)])
    dev = y - y.mean(axis=0)
    pop = np.einsum("bni,bnj->nij", dev, dev) / (args.bolts - 1)
    g0 = obs(nominal)
    print(f"{args.bolt}: {args.bolts} SYNTHETIC bolts, seed {args.seed}")
    print("tension_kN  propagation      eig(population / propagated)   shift/sd (f1, f2, f3)")
    for k, t in enumerate(TENSION_KN):
        shift = (y.mean(axis=0)[k] - g0[k]) / np.sqrt(np.diag(pop[k]))
        for label, cov in (("tangent", tangent[k]), ("+second order", tangent[k] + second[k])):
            li = np.linalg.inv(np.linalg.cholesky(cov))
            ev = np.linalg.eigvalsh(li @ pop[k] @ li.T)
            print(f"{t:10.1f}  {label:14s}  {np.array2string(ev, precision=3)}"
                  + (f"   {np.array2string(shift, precision=2)}" if label == "tangent" else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
