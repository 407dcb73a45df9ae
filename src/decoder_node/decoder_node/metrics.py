"""Decoding metrics: Pearson correlation and RMSE on the index-thumb midpoint, and per output.

Conventions (DESIGN.md, Evaluation protocol): the headline figure is the Pearson correlation
coefficient (PCC) between predicted and recorded midpoint, per axis and overall, where "overall" is
the PCC of the x, y and z columns concatenated into one vector; RMSE is given in centimetres and in
normalised units (divided by the training set's standard deviation of that quantity).
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

__all__ = ["AXES", "TARGET_NAMES", "midpoint", "pcc", "pcc_per_axis", "pcc_overall", "rmse",
           "regression_metrics", "mean_predictor_metrics"]

AXES = ("x", "y", "z")
#: The six decoded outputs: index finger (sensor 2) then thumb (sensor 3) positions.
TARGET_NAMES = ("Px2", "Py2", "Pz2", "Px3", "Py3", "Pz3")


def _as_2d(name: str, a) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2:
        raise ValueError(f"{name} must be (n_samples,) or (n_samples, n_columns), got shape {a.shape}")
    return a


def _check_pair(pred, true) -> tuple[np.ndarray, np.ndarray]:
    p, t = _as_2d("pred", pred), _as_2d("true", true)
    if p.shape != t.shape:
        raise ValueError(f"pred has shape {p.shape} but true has shape {t.shape}")
    if p.shape[0] < 2:
        raise ValueError(f"need at least 2 samples to score, got {p.shape[0]}")
    return p, t


def midpoint(y6) -> np.ndarray:
    """Index-thumb midpoint (N, 3) from the six outputs (N, 6) ordered index x,y,z then thumb x,y,z."""
    y6 = np.asarray(y6, dtype=np.float64)
    if y6.ndim != 2 or y6.shape[1] != 6:
        raise ValueError(f"expected (n, 6) index then thumb positions, got shape {y6.shape}")
    return 0.5 * (y6[:, :3] + y6[:, 3:])


def _pearson(a: np.ndarray, b: np.ndarray) -> float:
    if np.ptp(a) == 0 or np.ptp(b) == 0:
        return 0.0  # a constant prediction carries no correlation
    a = a - a.mean()
    b = b - b.mean()
    den = np.sqrt((a * a).sum() * (b * b).sum())
    if den == 0 or not np.isfinite(den):
        return 0.0  # a constant prediction carries no correlation
    return float((a * b).sum() / den)


def pcc_per_axis(pred, true) -> np.ndarray:
    """Pearson correlation of each column; a constant column scores 0."""
    p, t = _check_pair(pred, true)
    return np.array([_pearson(p[:, j], t[:, j]) for j in range(p.shape[1])])


def pcc_overall(pred, true) -> float:
    """Pearson correlation of all columns concatenated (x then y then z)."""
    p, t = _check_pair(pred, true)
    return _pearson(p.T.ravel(), t.T.ravel())


def mean_axis_pcc(pred, true) -> float:
    """Mean over columns of the per-column Pearson correlation (insensitive to offsets between axes)."""
    return float(np.mean(pcc_per_axis(pred, true)))


def pcc(pred, true, axes: Sequence[str] = AXES) -> dict:
    """PCC per axis and overall: ``{'x': .., 'y': .., 'z': .., 'overall': ..}``.

    Parameters
    ----------
    pred, true : array (N, D)
    axes : names of the D columns (default x, y, z)
    """
    p, t = _check_pair(pred, true)
    if len(axes) != p.shape[1]:
        axes = tuple(f"c{j}" for j in range(p.shape[1]))
    out = {a: float(v) for a, v in zip(axes, pcc_per_axis(p, t))}
    out["overall"] = pcc_overall(p, t)
    return out


def rmse(pred, true, axis: int | None = 0):
    """Root-mean-square error per column (axis=0) or over all values (axis=None), in the inputs' unit."""
    p, t = _check_pair(pred, true)
    return np.sqrt(np.mean((p - t) ** 2, axis=axis))


def regression_metrics(pred_m, true_m, *, target_std_m: Sequence[float] | None = None,
                       midpoint_std_m: Sequence[float] | None = None) -> dict:
    """All figures of one evaluation, from predictions and truth in metres (N, 6).

    Parameters
    ----------
    pred_m, true_m : array (N, 6)
        Index then thumb positions, m.
    target_std_m : sequence of 6 floats, optional
        Training standard deviation of each output, m, for RMSE in normalised units.
    midpoint_std_m : sequence of 3 floats, optional
        Training standard deviation of the midpoint per axis, m.

    Returns
    -------
    dict
        ``pcc_x, pcc_y, pcc_z, pcc_overall`` (midpoint), ``rmse_cm_x .. rmse_cm_overall``,
        ``rmse_norm_x .. rmse_norm_overall`` (when stds given), ``n_windows`` and ``per_output``:
        one dict per output name with ``pcc``, ``rmse_cm``, ``rmse_norm``.
    """
    p, t = _check_pair(pred_m, true_m)
    if p.shape[1] != 6:
        raise ValueError(f"expected 6 outputs (index then thumb x, y, z), got {p.shape[1]}")
    mp, mt = midpoint(p), midpoint(t)
    out: dict = {"n_windows": int(p.shape[0])}
    c = pcc(mp, mt)
    for a in AXES:
        out[f"pcc_{a}"] = c[a]
    out["pcc_overall"] = c["overall"]
    out["pcc_mean_axis"] = float(np.mean([c[a] for a in AXES]))
    r = rmse(mp, mt) * 100.0
    for j, a in enumerate(AXES):
        out[f"rmse_cm_{a}"] = float(r[j])
    out["rmse_cm_overall"] = float(rmse(mp, mt, axis=None) * 100.0)
    if midpoint_std_m is not None:
        s = np.asarray(midpoint_std_m, dtype=np.float64)
        e = (mp - mt) / s
        for j, a in enumerate(AXES):
            out[f"rmse_norm_{a}"] = float(np.sqrt(np.mean(e[:, j] ** 2)))
        out["rmse_norm_overall"] = float(np.sqrt(np.mean(e ** 2)))
    per = {}
    pc = pcc_per_axis(p, t)
    ro = rmse(p, t)
    std6 = None if target_std_m is None else np.asarray(target_std_m, dtype=np.float64)
    for j, name in enumerate(TARGET_NAMES):
        d = {"pcc": float(pc[j]), "rmse_cm": float(ro[j] * 100.0)}
        if std6 is not None:
            d["rmse_norm"] = float(ro[j] / std6[j])
        per[name] = d
    out["per_output"] = per
    return out


def mean_predictor_metrics(true_m, train_mean_m: Sequence[float], **std) -> dict:
    """Metrics of the model that always predicts the training mean (the floor any decoder must beat)."""
    t = _as_2d("true_m", true_m)
    pred = np.broadcast_to(np.asarray(train_mean_m, dtype=np.float64), t.shape)
    return regression_metrics(pred, t, **std)


def flat_row(metrics: Mapping, keys: Sequence[str] = ("pcc_x", "pcc_y", "pcc_z", "pcc_overall", "rmse_cm_overall",
                                                       "rmse_norm_overall")) -> dict:
    """The headline figures of a metrics dict, for a table row."""
    return {k: metrics.get(k, float("nan")) for k in keys}
