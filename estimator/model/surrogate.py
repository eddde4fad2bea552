"""Tabulated forward model f(N), zeta(N) of a bolt, for fast inversion and tracking.

Why the table is built the way it is
------------------------------------
- **Variable u = sqrt(N / N_table).** At low tension the lowest mode is a spring-supported
  rigid-like mode whose w^2 is analytic in N and vanishes at N = 0, so w ~ sqrt(N): smooth
  in u, singular in N. Elastic modes are analytic in N, hence even and smooth in u.
- **Tabulated quantities f and zeta f.** zeta f is analytic in N (Eq. 19 times w); zeta
  itself grows like d_e/(2w) as w -> 0.
- **Adaptive nodes.** Cubic splines on nodes that are subdivided until the spline matches
  the direct solve at every interval midpoint to 2e-7 (f) and 2e-4 (zeta), the last check
  over all intervals at once; the test suite checks 1e-6 and 1e-3 on fresh points.
- At N = 0 exactly the boundary is free and the rigid-like modes have zero frequency (the
  direct solve then reports the free-free elastic modes instead); the table follows the
  continuous branch N -> 0+, which is what an inversion needs. Its first node is at
  N = 1e-8 x the table's upper end (below a millinewton for the shipped bolts); below
  that node it holds the node's values, rather than extrapolating f towards zero where
  zeta = (zeta f)/f would blow up.

The table covers [0, 1.25 x the config's upper tension]; beyond it evaluation gives NaN
(never a silent clamp). Tables are cached in memory per model and on disk, keyed by a hash
of everything they depend on.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from estimator.atomic import write_bytes_atomic
from estimator.validation import as_positive_int

__all__ = ["BoltSurrogate", "build_surrogate", "cache_dir"]

log = logging.getLogger(__name__)

_VERSION = 1  # bump when the tabulation changes, to invalidate disk caches
_TABLE_MARGIN = 1.25  # table extends to this multiple of the config's upper tension
_U_MIN = 1e-4  # first node: N = 1e-8 N_table; below it the table holds the node's values
_TOL_F = 2e-7
_TOL_Z = 2e-4
_MAX_ROUNDS = 20


def cache_dir() -> Path | None:
    """Folder of the on-disk surrogate cache, or None when disabled.

    ``BOLT_TENSION_CACHE`` overrides it; ``BOLT_TENSION_CACHE=off`` disables it. The
    default is ``$XDG_CACHE_HOME/bolt-tension`` or ``~/.cache/bolt-tension``.
    """
    env = os.environ.get("BOLT_TENSION_CACHE")
    if env is not None:
        return None if env.strip().lower() in ("", "0", "off", "no", "false") else Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "bolt-tension"


@dataclass(frozen=True)
class BoltSurrogate:
    """Cubic-spline tabulation of the bolt's modal frequencies and damping ratios.

    Attributes
    ----------
    name : str
        Bolt type.
    n_modes : int
        Number of modes tabulated.
    tension_range_N : tuple of float
        The config's calibrated tension range (N).
    table_max_N : float
        Upper end of the tabulated range (N).
    u_nodes : ndarray
        Nodes in u = sqrt(N / table_max_N).
    frequency_nodes_hz, zeta_f_nodes_hz : ndarray, shape (n_nodes, n_modes)
        Tabulated f and zeta f (Hz) at the nodes.
    """

    name: str
    n_modes: int
    tension_range_N: tuple[float, float]
    table_max_N: float
    u_nodes: np.ndarray
    frequency_nodes_hz: np.ndarray
    zeta_f_nodes_hz: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "_f", CubicSpline(self.u_nodes, self.frequency_nodes_hz))
        object.__setattr__(self, "_z", CubicSpline(self.u_nodes, self.zeta_f_nodes_hz))
        object.__setattr__(self, "_df", self._f.derivative())

    def _u(self, tension_N):
        t = np.asarray(tension_N, dtype=float)
        inside = (t >= 0) & (t <= self.table_max_N)
        u = np.sqrt(np.where(inside, t, 0.0) / self.table_max_N)
        return t, np.maximum(u, self.u_nodes[0]), inside

    def evaluate(self, tension_N):
        """Frequencies (Hz) and damping ratios at ``tension_N`` (N).

        Returns
        -------
        (frequency_hz, damping_ratio) : tuple of ndarray, each of shape
        ``(n_modes,) + shape(tension_N)``; NaN outside [0, table_max_N].
        """
        t, u, inside = self._u(tension_N)
        f = np.moveaxis(self._f(u), -1, 0)
        z = np.moveaxis(self._z(u), -1, 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            zeta = z / f
        f = np.where(inside, f, np.nan)
        zeta = np.where(inside, zeta, np.nan)
        return f, zeta

    def _check_mode(self, mode: int) -> int:
        mode = as_positive_int(mode, "mode")
        if mode > self.n_modes:
            raise ValueError(f"mode must be in 1..{self.n_modes}, got {mode}")
        return mode

    def frequency_hz(self, tension_N, mode: int = 1):
        """Frequency (Hz) of ``mode`` at ``tension_N`` (N)."""
        return self.evaluate(tension_N)[0][self._check_mode(mode) - 1]

    def damping_ratio(self, tension_N, mode: int = 1):
        """Damping ratio of ``mode`` at ``tension_N`` (N)."""
        return self.evaluate(tension_N)[1][self._check_mode(mode) - 1]

    def dfrequency_dtension(self, tension_N, mode: int = 1):
        """df/dN (Hz/N) of ``mode`` at ``tension_N`` (N); steep near N = 0 for a rigid-like
        mode (f ~ sqrt(N)), held at the first node's value below it."""
        i = self._check_mode(mode) - 1
        t, u, inside = self._u(tension_N)
        dfdu = np.moveaxis(self._df(u), -1, 0)[i]
        dudn = 0.5 / (u * self.table_max_N)  # u >= the first node, never 0
        return np.where(inside, dfdu * dudn, np.nan)

    def to_pandas(self):
        """The nodes as a table (tension in kN)."""
        import pandas as pd

        cols = {"tension_kN": self.u_nodes**2 * self.table_max_N / 1e3}
        for m in range(self.n_modes):
            cols[f"frequency_hz_mode{m + 1}"] = self.frequency_nodes_hz[:, m]
            cols[f"damping_ratio_mode{m + 1}"] = (self.zeta_f_nodes_hz[:, m]
                                                  / self.frequency_nodes_hz[:, m])
        return pd.DataFrame(cols)


def _cache_key(bolt, n_modes: int, table_max_n: float) -> str:
    cfg = bolt.config
    payload = {
        "v": _VERSION, "n_modes": n_modes, "table_max_N": table_max_n,
        "geometry": vars(cfg.geometry), "material": vars(cfg.material),
        "boundary": vars(cfg.boundary), "damping": vars(cfg.damping),
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:24]


def _direct(bolt, u, table_max_n, n_modes):
    res = bolt.modes(u**2 * table_max_n, n_modes)
    return res.frequency_hz.T, (res.damping_ratio * res.frequency_hz).T


def build_surrogate(bolt, n_modes: int | None = None, *, disk_cache: bool = True
                    ) -> BoltSurrogate:
    """Tabulate ``bolt`` (a :class:`~estimator.model.bolt.BoltModel`) for ``n_modes`` modes.

    Parameters
    ----------
    bolt : BoltModel
        The bolt model.
    n_modes : int, optional
        Number of modes (default: the config's).
    disk_cache : bool
        Read and write the on-disk cache (see :func:`cache_dir`).
    """
    n_modes = as_positive_int(bolt.config.n_modes if n_modes is None else n_modes, "n_modes")
    lo_n, hi_n = bolt.tension_range_N
    table_max_n = _TABLE_MARGIN * hi_n
    key = _cache_key(bolt, n_modes, table_max_n)
    folder = cache_dir() if disk_cache else None
    path = folder / f"{bolt.name}-{key}.npz" if folder is not None else None
    if path is not None and path.is_file():
        try:
            with np.load(path) as data:
                return BoltSurrogate(bolt.name, n_modes, (lo_n, hi_n), table_max_n,
                                     data["u"], data["f"], data["z"])
        except (OSError, KeyError, ValueError):
            log.warning("ignoring unreadable surrogate cache %s", path)

    log.info("building the %s surrogate (%d modes)", bolt.name, n_modes)
    # Denser start at low tension, where the rigid-like mode veers into bending.
    u = np.unique(np.concatenate([[_U_MIN], np.linspace(0.0, 0.3, 25)[1:],
                                  np.linspace(0.3, 1.0, 15)]))
    f, z = _direct(bolt, u, table_max_n, n_modes)
    dirty = np.ones(u.size - 1, dtype=bool)
    full_check = False
    for _ in range(_MAX_ROUNDS):
        idx = np.nonzero(dirty)[0]
        sf, sz = CubicSpline(u, f), CubicSpline(u, z)
        mid = 0.5 * (u[idx] + u[idx + 1])
        fm, zm = _direct(bolt, mid, table_max_n, n_modes)
        err_f = np.max(np.abs(sf(mid) - fm) / np.abs(fm), axis=1) / _TOL_F
        zscale = np.maximum(np.abs(zm), 1e-12 * np.max(np.abs(z)) + 1e-300)
        err_z = np.max(np.abs(sz(mid) - zm) / zscale, axis=1) / _TOL_Z
        err = np.maximum(err_f, err_z)
        bad = err > 1.0
        if not bad.any():
            if full_check or dirty.all():
                break
            dirty[:] = True  # local checks passed: confirm on every interval
            full_check = True
            continue
        full_check = False
        # Spline error ~ h^4: split a failing interval into k parts to pass in one go.
        new_u = []
        for i, e in zip(idx[bad], err[bad], strict=True):
            k = int(np.clip(np.ceil(1.3 * e**0.25), 2, 8))
            new_u.append(u[i] + (u[i + 1] - u[i]) * np.arange(1, k) / k)
        new_u = np.concatenate(new_u)
        nf, nz = _direct(bolt, new_u, table_max_n, n_modes)
        u = np.concatenate([u, new_u])
        f = np.concatenate([f, nf])
        z = np.concatenate([z, nz])
        order = np.argsort(u)
        u, f, z = u[order], f[order], z[order]
        # Re-check the intervals near the new nodes (the spline changes mostly nearby).
        is_new = np.isin(u, new_u)
        near = np.convolve(is_new.astype(float), np.ones(7), mode="same") > 0
        dirty = near[:-1] | near[1:]
    else:
        log.warning("%s surrogate did not reach its tolerance in %d rounds", bolt.name,
                    _MAX_ROUNDS)
    log.info("%s surrogate: %d nodes", bolt.name, u.size)
    sur = BoltSurrogate(bolt.name, n_modes, (lo_n, hi_n), table_max_n, u, f, z)
    if path is not None:
        try:
            buf = io.BytesIO()
            np.savez(buf, u=u, f=f, z=z)
            write_bytes_atomic(path, buf.getvalue())
        except OSError as exc:  # a read-only home is not an error
            log.debug("surrogate cache not written: %s", exc)
    return sur
