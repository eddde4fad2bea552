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
(never a silent clamp).

Caching
-------
Building a table costs 0.2-0.7 s (hundreds of direct solves), more than the rest of a
one-file run, so tables are cached in memory per model and on disk (:func:`cache_dir`), in a
file named by a hash of everything the table depends on: the config's geometry, material,
boundary and damping sections, the tension range, the number of modes, the package version
and the source code of the beam, bolt and surrogate modules. The key is stored inside the
file as well. A cache file that cannot be read, holds another key or fails the sanity checks
is rebuilt (with a debug log line); writes are atomic, so concurrent workers never read half
a file.

Evaluation is one compiled spline call for every mode and both quantities: the inversion and
the tracker call it hundreds of times per signal.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from estimator.atomic import write_bytes_atomic
from estimator.constants import N_PER_KN
from estimator.exceptions import ModelError
from estimator.validation import as_positive_int

__all__ = ["BoltSurrogate", "build_surrogate", "cache_dir", "cache_key"]

logger = logging.getLogger(__name__)

_VERSION = 2  # bump when the tabulation changes, to invalidate disk caches
# The table is a function of these modules' code: a change in any of them is a new cache key.
_CODE_FILES = ("beam.py", "bolt.py", "surrogate.py")
_TABLE_MARGIN = 1.25  # table extends to this multiple of the config's upper tension
_U_MIN = 1e-4  # first node: N = 1e-8 N_table; below it the table holds the node's values
_TOL_F = 2e-7
_TOL_Z = 2e-4
_MAX_ROUNDS = 20


def cache_dir() -> Path | None:
    """Folder of the on-disk surrogate cache, or None when disabled.

    ``BOLT_TENSION_CACHE`` overrides it; ``BOLT_TENSION_CACHE=off`` disables it. The
    default is ``$XDG_CACHE_HOME/bolt-tension`` or ``~/.cache/bolt-tension``.

    Returns
    -------
    Path or None
        The folder (created on the first write), or None when the cache is off.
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
        """Build the spline of the nodes (one for f and zeta f of every mode)."""
        from scipy.interpolate import CubicSpline  # only when a table is made or loaded

        # One spline over the columns [f of each mode, zeta f of each mode]: every evaluation
        # is a single compiled call (the columns are independent not-a-knot splines).
        both = CubicSpline(self.u_nodes, np.concatenate(
            [self.frequency_nodes_hz, self.zeta_f_nodes_hz], axis=1))
        object.__setattr__(self, "_fz", both)
        object.__setattr__(self, "_dfz", both.derivative())

    def _u(self, tension_N):
        """u = sqrt(N / table_max_N) held at the first node, and the in-table mask."""
        t = np.asarray(tension_N, dtype=float)
        inside = (t >= 0) & (t <= self.table_max_N)
        u = np.sqrt(np.where(inside, t, 0.0) / self.table_max_N)
        return t, np.maximum(u, self.u_nodes[0]), inside

    def evaluate(self, tension_N):
        """Frequencies and damping ratios of every mode at ``tension_N``.

        Parameters
        ----------
        tension_N : float or array_like
            Axial tension, N.

        Returns
        -------
        (frequency_hz, damping_ratio) : tuple of ndarray
            Frequencies (Hz) and damping ratios (dimensionless), each of shape
            ``(n_modes,) + shape(tension_N)``; NaN outside [0, table_max_N].
        """
        t, u, inside = self._u(tension_N)
        fz = np.moveaxis(self._fz(u), -1, 0)
        f, z = fz[:self.n_modes], fz[self.n_modes:]
        with np.errstate(divide="ignore", invalid="ignore"):
            zeta = z / f
        f = np.where(inside, f, np.nan)
        zeta = np.where(inside, zeta, np.nan)
        return f, zeta

    def _check_mode(self, mode: int) -> int:
        """``mode`` as an int in 1..n_modes, else ModelError."""
        mode = as_positive_int(mode, "mode", error=ModelError)
        if mode > self.n_modes:
            raise ModelError(f"mode must be in 1..{self.n_modes}, got {mode}")
        return mode

    def frequency_hz(self, tension_N, mode: int = 1):
        """Frequency of one mode.

        Parameters
        ----------
        tension_N : float or array_like
            Axial tension, N.
        mode : int
            Mode number, 1..n_modes.

        Returns
        -------
        ndarray
            Frequency, Hz (NaN outside the table).

        Raises
        ------
        ModelError
            For a mode outside 1..n_modes.
        """
        return self.evaluate(tension_N)[0][self._check_mode(mode) - 1]

    def damping_ratio(self, tension_N, mode: int = 1):
        """Damping ratio of one mode.

        Parameters
        ----------
        tension_N : float or array_like
            Axial tension, N.
        mode : int
            Mode number, 1..n_modes.

        Returns
        -------
        ndarray
            Damping ratio, dimensionless (NaN outside the table).

        Raises
        ------
        ModelError
            For a mode outside 1..n_modes.
        """
        return self.evaluate(tension_N)[1][self._check_mode(mode) - 1]

    def dfrequency_dtension(self, tension_N, mode: int = 1):
        """Slope df/dN of one mode; steep near N = 0 for a rigid-like mode (f ~ sqrt(N)),
        held at the first node's value below it.

        Parameters
        ----------
        tension_N : float or array_like
            Axial tension, N.
        mode : int
            Mode number, 1..n_modes.

        Returns
        -------
        ndarray
            df/dN, Hz/N (NaN outside the table).

        Raises
        ------
        ModelError
            For a mode outside 1..n_modes.
        """
        k = self._check_mode(mode) - 1
        t, u, inside = self._u(tension_N)
        dfdu = np.moveaxis(self._dfz(u), -1, 0)[k]
        dudn = 0.5 / (u * self.table_max_N)  # u >= the first node, never 0
        return np.where(inside, dfdu * dudn, np.nan)

    def to_pandas(self):
        """The nodes as a table.

        Returns
        -------
        pandas.DataFrame
            ``tension_kN`` and, per mode, ``frequency_hz_mode<k>`` (Hz) and
            ``damping_ratio_mode<k>`` (dimensionless).
        """
        import pandas as pd

        cols = {"tension_kN": self.u_nodes**2 * self.table_max_N / N_PER_KN}
        for m in range(self.n_modes):
            cols[f"frequency_hz_mode{m + 1}"] = self.frequency_nodes_hz[:, m]
            cols[f"damping_ratio_mode{m + 1}"] = (self.zeta_f_nodes_hz[:, m]
                                                  / self.frequency_nodes_hz[:, m])
        return pd.DataFrame(cols)


def _code_version() -> str:
    """Package version and a hash of the modules the table depends on."""
    import estimator

    h = hashlib.sha256(estimator.__version__.encode())
    here = Path(__file__).parent
    for name in _CODE_FILES:
        try:
            h.update((here / name).read_bytes())
        except OSError:  # a zipped install: fall back on the version alone
            h.update(name.encode())
    return h.hexdigest()[:16]


def cache_key(bolt, n_modes: int | None = None) -> str:
    """The disk-cache key of a bolt's table: a hash of what the table depends on.

    Parameters
    ----------
    bolt : BoltModel
        The bolt model.
    n_modes : int, optional
        Number of modes (default: the config's).

    Returns
    -------
    str
        24 hex digits: the config's geometry, material, boundary and damping, the tension
        range, the number of modes, the tabulation version and :func:`_code_version`.
    """
    cfg = bolt.config
    n_modes = as_positive_int(cfg.n_modes if n_modes is None else n_modes, "n_modes",
                              error=ModelError)
    payload = {
        "v": _VERSION, "code": _code_version(), "n_modes": n_modes,
        "table_max_N": _TABLE_MARGIN * bolt.tension_range_N[1],
        "tension_range_N": list(bolt.tension_range_N),
        "geometry": vars(cfg.geometry), "material": vars(cfg.material),
        "boundary": vars(cfg.boundary), "damping": vars(cfg.damping),
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()
                          ).hexdigest()[:24]


def _read_cache(path: Path, key: str, n_modes: int):
    """The cached nodes (u, f, zeta f), or None (with a debug line) if corrupt or stale."""
    try:
        with np.load(path, allow_pickle=False) as data:
            stored = str(data["key"])
            u, f, z = (np.array(data[k], dtype=float) for k in ("u", "f", "z"))
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        logger.debug("surrogate cache %s is unreadable (%s): rebuilding", path, exc)
        return None
    problem = None
    if stored != key:
        problem = "it was made for another config or code version"
    elif u.ndim != 1 or u.size < 4 or f.shape != (u.size, n_modes) or z.shape != f.shape:
        problem = "its arrays have the wrong shape"
    elif not (np.all(np.isfinite(u)) and np.all(np.isfinite(f)) and np.all(np.isfinite(z))
              and np.all(np.diff(u) > 0)):
        problem = "its nodes are not finite and increasing"
    if problem is not None:
        logger.debug("surrogate cache %s is stale or corrupt (%s): rebuilding", path, problem)
        return None
    return u, f, z


def _write_cache(path: Path, key: str, u, f, z) -> None:
    """Write the nodes atomically; a read-only cache folder is not an error."""
    try:
        buf = io.BytesIO()
        np.savez(buf, key=np.array(key), u=u, f=f, z=z)
        write_bytes_atomic(path, buf.getvalue())
    except OSError as exc:
        logger.debug("surrogate cache not written: %s", exc)


def _direct(bolt, u, table_max_n, n_modes):
    """Direct solve at nodes ``u``: f and zeta f (Hz), shape (len(u), n_modes)."""
    res = bolt.modes(u**2 * table_max_n, n_modes)
    return res.frequency_hz.T, (res.damping_ratio * res.frequency_hz).T


def build_surrogate(bolt, n_modes: int | None = None, *, disk_cache: bool = True
                    ) -> BoltSurrogate:
    """Tabulate ``bolt`` for ``n_modes`` modes, or load the table from the disk cache.

    Parameters
    ----------
    bolt : BoltModel
        The bolt model (:class:`~estimator.model.bolt.BoltModel`).
    n_modes : int, optional
        Number of modes (default: the config's).
    disk_cache : bool
        Read and write the on-disk cache (see :func:`cache_dir`).

    Returns
    -------
    BoltSurrogate
        The table over [0, 1.25 x the config's upper tension] (N).

    Raises
    ------
    ModelError
        For an invalid ``n_modes``.
    """
    n_modes = as_positive_int(bolt.config.n_modes if n_modes is None else n_modes, "n_modes",
                              error=ModelError)
    lo_n, hi_n = bolt.tension_range_N
    table_max_n = _TABLE_MARGIN * hi_n
    folder = cache_dir() if disk_cache else None
    key = path = None
    if folder is not None:
        key = cache_key(bolt, n_modes)
        path = folder / f"{bolt.name}-{key}.npz"
        if path.is_file():
            cached = _read_cache(path, key, n_modes)
            if cached is not None:
                return BoltSurrogate(bolt.name, n_modes, (lo_n, hi_n), table_max_n, *cached)

    u, f, z = _tabulate(bolt, n_modes, table_max_n)
    sur = BoltSurrogate(bolt.name, n_modes, (lo_n, hi_n), table_max_n, u, f, z)
    if path is not None:
        _write_cache(path, key, u, f, z)
    return sur


def _tabulate(bolt, n_modes: int, table_max_n: float):
    """Adaptive nodes (u, f, zeta f) meeting the tolerances (see the module docstring)."""
    from scipy.interpolate import CubicSpline

    logger.info("building the %s surrogate (%d modes)", bolt.name, n_modes)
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
        logger.warning("%s surrogate did not reach its tolerance in %d rounds", bolt.name,
                       _MAX_ROUNDS)
    logger.info("%s surrogate: %d nodes", bolt.name, u.size)
    return u, f, z
