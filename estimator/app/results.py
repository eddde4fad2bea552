"""The results of a batch as a table (the results CSV) and as JSON (``--json``).

``estimate-tension`` and ``tension-server`` both call these functions, so the CSV and the
JSON a user gets are the same whichever door they came in through. Tensions are in kN
(``N_PER_KN``), frequencies in Hz, damping ratios dimensionless.
"""

from __future__ import annotations

import math
from pathlib import Path

from estimator.atomic import write_text_atomic
from estimator.constants import N_PER_KN

__all__ = ["RESULTS_COLUMNS", "results_table", "results_json", "write_results_csv",
           "tracking_of", "model_check_status"]

RESULTS_COLUMNS = ["file", "sequence", "step", "frequency_hz", "frequency_std_hz",
                   "damping_ratio", "damping_ratio_std", "tension_kN_median",
                   "tension_kN_mean", "tension_kN_std", "tension_kN_ci90_low",
                   "tension_kN_ci90_high", "tracked_tension_kN", "tracked_tension_kN_std",
                   "filtered_tension_kN", "filtered_tension_kN_std", "tracking", "model_check",
                   "status", "message"]


def _finite_or_none(value):
    """``value`` as float, or None when it is not finite (an empty CSV cell)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def model_check_status(estimate) -> str:
    """The ``model_check`` cell of one estimate: ``"ok"``, ``"inconsistent"`` or ``""``.

    Parameters
    ----------
    estimate : SignalEstimate
        One file's result; ``model_check`` is read when the pipeline provides it.

    Returns
    -------
    str
        The status, or "" when there is no check (an error row, or an older pipeline).
    """
    check = getattr(estimate, "model_check", None)
    if not isinstance(check, dict):
        return ""
    return str(check.get("status") or "")


def tracking_of(result, estimate) -> dict | None:
    """Tracking check of one file's step: ``{"status": "ok"|"inconsistent"|"", "nis": x}``.

    Parameters
    ----------
    result : SequenceResult
        The file's sequence.
    estimate : SignalEstimate
        The file.

    Returns
    -------
    dict or None
        None when the sequence was not tracked; ``nis`` (dimensionless) is None when the
        tracker gives none for that step.
    """
    if result.track is None or estimate.step not in result.track_steps:
        return None
    i = result.track_steps.index(estimate.step)
    status = getattr(result.track, "step_status", None)
    nis = getattr(result.track, "nis", None)
    return {"status": str(status[i]) if status is not None and len(status) > i else "",
            "nis": _finite_or_none(nis[i]) if nis is not None and len(nis) > i else None}


def results_table(results):
    """One row per recording with the columns of :data:`RESULTS_COLUMNS`: the results CSV.

    Parameters
    ----------
    results : list of SequenceResult
        From :func:`estimator.app.batch.estimate_paths`.

    Returns
    -------
    pandas.DataFrame
        Tensions in kN; empty cells (None) where a value does not apply: an error row has
        no numbers, and an independent file has no sequence, step or tracked values.
    """
    import pandas as pd

    rows = []
    for res in results:
        for e in res.estimates:
            row = dict.fromkeys(RESULTS_COLUMNS)
            row.update(file=e.file, sequence=res.sequence.table_name, step=e.step,
                       status=e.status, message=e.message, model_check=model_check_status(e))
            m, p = (e.mode, e.posterior) if e.ok else (None, None)
            if m is not None:
                row.update(frequency_hz=m.frequency_hz, frequency_std_hz=m.frequency_std_hz,
                           damping_ratio=m.damping_ratio,
                           damping_ratio_std=m.damping_ratio_std)
            if p is not None:
                row.update(tension_kN_median=p.median_N / N_PER_KN,
                           tension_kN_mean=p.mean_N / N_PER_KN,
                           tension_kN_std=p.std_N / N_PER_KN,
                           tension_kN_ci90_low=p.ci90_N[0] / N_PER_KN,
                           tension_kN_ci90_high=p.ci90_N[1] / N_PER_KN)
            if e.tracked is not None:
                row.update(tracked_tension_kN=e.tracked["mean"],
                           tracked_tension_kN_std=e.tracked["std"],
                           filtered_tension_kN=e.tracked["filtered_mean"],
                           filtered_tension_kN_std=e.tracked["filtered_std"])
            check = tracking_of(res, e)
            row["tracking"] = check["status"] if check is not None else ""
            rows.append({k: (_finite_or_none(v) if isinstance(v, float) else v)
                         for k, v in row.items()})
    table = pd.DataFrame(rows, columns=RESULTS_COLUMNS)
    table["step"] = table["step"].astype("Int64")  # integers, empty for independent files
    return table


def _jsonable(obj):
    """Plain JSON types: numpy scalars and arrays become Python ones, NaN and inf None."""
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def results_json(results):
    """Exactly what ``estimate-tension --json`` prints: one object per recording.

    Each object is :meth:`SignalEstimate.to_dict` plus ``sequence`` (the tracked sequence's
    name, or None for an independent file) and, in a tracked sequence, ``tracking``:
    ``{"status": "ok"|"inconsistent"|"", "nis": float or None}``. The sequence's tracking
    warnings that concern the file's step, and the sequence-wide ones, join its ``warnings``.

    Parameters
    ----------
    results : list of SequenceResult
        From :func:`estimator.app.batch.estimate_paths`.

    Returns
    -------
    dict or list of dict
        A dict for a single recording, else a list in table order. Only JSON types: NaN
        becomes None.
    """
    out = []
    for res in results:
        for e in res.estimates:
            d = e.to_dict()
            d["sequence"] = res.sequence.table_name or None
            check = tracking_of(res, e)
            if check is not None:
                d["tracking"] = check
                d["warnings"] = list(d.get("warnings", [])) + res.warnings_for(e.step)
            out.append(_jsonable(d))
    return out[0] if len(out) == 1 else out


def write_results_csv(table, path) -> Path:
    """Write a results table as CSV, atomically (never half a file).

    Parameters
    ----------
    table : pandas.DataFrame
        From :func:`results_table`.
    path : str or path
        The CSV to write.

    Returns
    -------
    Path
        ``path``.
    """
    return write_text_atomic(path, table.to_csv(index=False))
