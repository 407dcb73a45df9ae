"""Decoding metrics: Pearson correlation and RMSE on the index-thumb midpoint, and per output.

Conventions (docs/design.md, Evaluation protocol): the headline figures are, on the index-thumb
midpoint, the Pearson correlation coefficient (PCC) per axis, the mean of the three axes' PCCs and
the RMSE in centimetres (over the x, y and z values), each beside the floor of a predictor that
always outputs the training mean (PCC 0 by definition, since a constant carries no correlation) and
with a 95 % bootstrap interval over test lifts (:func:`headline_metrics`). The paper's "overall"
PCC, the x, y and z columns concatenated into one vector, is kept only under the name
``pcc_concat_paper`` / "concatenated PCC (paper's)": the offsets between the axes' means make it
high for any predictor, the training mean included.

One PCC (:func:`pearson`: 0 for a constant input, NaN for fewer than ``min_points`` points) and one
midpoint (:func:`midpoint`) serve the whole project.
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from bci_data.kinematics import midpoint  # noqa: F401 - one midpoint, re-exported for callers here

__all__ = ["AXES", "TARGET_NAMES", "HEADLINE", "midpoint", "pearson", "pcc", "pcc_per_axis", "concatenated_pcc",
           "mean_axis_pcc", "rmse", "regression_metrics", "mean_predictor_metrics", "headline_metrics",
           "headline_point", "split_by_lift", "format_headline", "bootstrap_lift_counts", "HEADLINE_LABELS",
           "point_statistics", "figures_from_statistics", "subset_figures", "run_accuracy", "lift_statistics",
           "paired_bootstrap", "residual_headline", "timing_headline", "per_lift_figures", "RESIDUAL",
           "timing_lift_statistics", "pooled_timing_figures"]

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




def pearson(a, b, *, min_points: int = 2) -> float:
    """Pearson correlation of two vectors: the project's one PCC.

    A constant vector carries no correlation: 0 (so the training-mean predictor scores 0). Fewer
    than `min_points` points: NaN (nothing to score).
    """
    a = np.asarray(a, dtype=np.float64).ravel()
    b = np.asarray(b, dtype=np.float64).ravel()
    if a.shape != b.shape:
        raise ValueError(f"pearson needs two vectors of one length, got {a.shape} and {b.shape}")
    if a.size < max(2, int(min_points)):
        return float("nan")
    if np.ptp(a) == 0 or np.ptp(b) == 0:
        return 0.0  # a constant prediction carries no correlation
    a = a - a.mean()
    b = b - b.mean()
    den = np.sqrt((a * a).sum() * (b * b).sum())
    if den == 0 or not np.isfinite(den):
        return 0.0
    return float((a * b).sum() / den)


_pearson = pearson


def pcc_per_axis(pred, true) -> np.ndarray:
    """Pearson correlation of each column; a constant column scores 0."""
    p, t = _check_pair(pred, true)
    return np.array([_pearson(p[:, j], t[:, j]) for j in range(p.shape[1])])


def concatenated_pcc(pred, true) -> float:
    """Pearson correlation of all columns concatenated (x then y then z): the paper's PCC, stored
    under the key ``pcc_overall`` in the metrics (and ``pcc_concat_paper`` in the headline)."""
    p, t = _check_pair(pred, true)
    return _pearson(p.T.ravel(), t.T.ravel())


def mean_axis_pcc(pred, true, *, min_points: int = 2) -> float:
    """Mean over columns of the per-column Pearson correlation (insensitive to offsets between axes): the
    headline PCC. NaN with fewer than `min_points` points."""
    p, t = _as_2d("pred", pred), _as_2d("true", true)
    if p.shape != t.shape:
        raise ValueError(f"pred has shape {p.shape} but true has shape {t.shape}")
    if p.shape[0] < max(2, int(min_points)):
        return float("nan")
    return float(np.mean([pearson(p[:, j], t[:, j]) for j in range(p.shape[1])]))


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
    out["overall"] = concatenated_pcc(p, t)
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
    out["pcc_overall"] = c["overall"]  # the paper's concatenated PCC (kept under its old key too)
    out["pcc_concat_paper"] = c["overall"]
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


# ---------------------------------------------------------------------------------------------------
# Headline metrics with the training-mean floor and bootstrap intervals over test lifts
# ---------------------------------------------------------------------------------------------------
#: The headline figures, in table order: per-axis PCC, their mean, RMSE (cm), and the paper's
#: concatenated PCC (shown only under that name).
HEADLINE = ("pcc_x", "pcc_y", "pcc_z", "pcc_mean", "rmse_cm", "pcc_concat_paper")
#: How each headline figure is labelled in tables.
HEADLINE_LABELS = {"pcc_x": "PCC x", "pcc_y": "PCC y", "pcc_z": "PCC z", "pcc_mean": "PCC mean of x,y,z",
                   "rmse_cm": "RMSE (cm)", "pcc_concat_paper": "concatenated PCC (paper's)"}


def _as_midpoints(name: str, a) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] not in (3, 6):
        raise ValueError(f"{name}: each lift must be (n, 6) index then thumb, or (n, 3) midpoint positions, "
                         f"got shape {a.shape}")
    return midpoint(a) if a.shape[1] == 6 else a


def split_by_lift(y, lift_of) -> list[np.ndarray]:
    """Rows of `y` grouped by `lift_of` (one array per lift, in order of first appearance)."""
    y = np.asarray(y)
    lift_of = np.asarray(lift_of).reshape(-1)
    if lift_of.shape[0] != y.shape[0]:
        raise ValueError(f"lift_of has {lift_of.shape[0]} entries for {y.shape[0]} rows")
    order = list(dict.fromkeys(lift_of.tolist()))
    return [y[lift_of == k] for k in order]


def _lift_stats(pred_by_lift: Sequence[np.ndarray], true_by_lift: Sequence[np.ndarray],
                centre: np.ndarray) -> np.ndarray:
    """Sufficient statistics per lift and axis (L, 3, 6): n, sum p, sum t, sum p^2, sum t^2, sum p t
    (positions shifted by the scalar `centre`, which changes no PCC, the concatenated one included, and
    keeps the sums well conditioned)."""
    out = np.zeros((len(pred_by_lift), 3, 6))
    for i, (p, t) in enumerate(zip(pred_by_lift, true_by_lift)):
        p = p - centre
        t = t - centre
        out[i, :, 0] = p.shape[0]
        out[i, :, 1] = p.sum(axis=0)
        out[i, :, 2] = t.sum(axis=0)
        out[i, :, 3] = (p * p).sum(axis=0)
        out[i, :, 4] = (t * t).sum(axis=0)
        out[i, :, 5] = (p * t).sum(axis=0)
    return out


def lift_statistics(pred_by_lift: Sequence, true_by_lift: Sequence, centre: float | None = None) -> np.ndarray:
    """Summed statistics per lift (L, 3, 6) of midpoints (or index-then-thumb positions) by lift, whose
    sums over any resample of the lifts give that resample's headline figures
    (:func:`figures_from_statistics`). `centre` (default: the truth's mean) changes no figure."""
    t_l = [_as_midpoints("true_by_lift", t) for t in true_by_lift]
    p_l = [_as_midpoints("pred_by_lift", p) for p in pred_by_lift]
    if len(t_l) != len(p_l):
        raise ValueError(f"{len(t_l)} lifts of truth but {len(p_l)} of predictions")
    for i, (p, t) in enumerate(zip(p_l, t_l)):
        if p.shape != t.shape:
            raise ValueError(f"lift {i}: prediction shape {p.shape} differs from truth {t.shape}")
    if centre is None:
        centre = float(np.concatenate(t_l).mean()) if t_l else 0.0
    return _lift_stats(p_l, t_l, float(centre))


def _interval(v: np.ndarray, ci: float) -> tuple[float, float]:
    lo_q, hi_q = 50 * (1 - ci), 100 - 50 * (1 - ci)
    with np.errstate(all="ignore"):
        if not np.isfinite(v).any():
            return float("nan"), float("nan")
        return tuple(float(x) for x in np.nanpercentile(v, [lo_q, hi_q]))


def paired_bootstrap(stats_a: np.ndarray, stats_b: np.ndarray, *, n_boot: int = 1000, ci: float = 0.95,
                     seed: int = 0, figures: Sequence[str] = HEADLINE) -> dict:
    """Paired bootstrap over lifts of the difference between two predictors scored on the same lifts.

    Parameters
    ----------
    stats_a : array (L, 3, 6)
        Per-lift statistics of predictor A (:func:`lift_statistics`, or sums of
        :func:`point_statistics` over a lift's points, e.g. a copilot's accepted subset).
    stats_b : array (L, 3, 6) or (D, L, 3, 6)
        The same of predictor B on the same L lifts; with a leading D (e.g. D random drops), B's
        figures are the mean over the D draws in every resample.
    n_boot, ci, seed : resamples of the lifts, interval level, seed.
    figures : which headline figures.

    Returns
    -------
    dict
        For each figure ``f``: ``f_a``, ``f_b``, ``f_diff`` (A minus B on all lifts), ``f_diff_lo``,
        ``f_diff_hi`` (the interval of the difference over the same resamples for both) and
        ``f_p_not_better`` (the share of resamples where the difference is <= 0, or >= 0 for ``rmse_cm``:
        where A is not better); ``n_lifts``, ``n_boot``, ``ci``.
    """
    a = np.asarray(stats_a, np.float64)
    b = np.asarray(stats_b, np.float64)
    if a.ndim != 3 or a.shape[1:] != (3, 6):
        raise ValueError(f"stats_a must be (L, 3, 6), got {a.shape}")
    if b.ndim == 3:
        b = b[None]
    if b.ndim != 4 or b.shape[1:] != a.shape:
        raise ValueError(f"stats_b must be {a.shape} or (D, {', '.join(map(str, a.shape))}), got {np.shape(stats_b)}")
    if not 0.0 < float(ci) < 1.0:
        raise ValueError(f"ci must be in (0, 1), got {ci!r}")
    n_lifts = a.shape[0]
    fa, fb = _figures(a.sum(0)), _figures(b.sum(1))
    out: dict = {"n_lifts": n_lifts, "n_boot": int(n_boot), "ci": float(ci)}
    for f in figures:
        out[f"{f}_a"] = float(fa[f])
        out[f"{f}_b"] = float(np.nanmean(fb[f]))
        out[f"{f}_diff"] = out[f"{f}_a"] - out[f"{f}_b"]
    if n_boot and n_lifts:
        counts = bootstrap_lift_counts(n_lifts, int(n_boot), seed)
        ba = _figures(np.tensordot(counts, a, axes=1))                       # (n_boot,)
        bb = _figures(np.einsum("bl,dlij->bdij", counts, b))                 # (n_boot, D)
        for f in figures:
            with np.errstate(all="ignore"):
                diff = ba[f] - np.nanmean(bb[f], axis=1)
            out[f"{f}_diff_lo"], out[f"{f}_diff_hi"] = _interval(diff, ci)
            worse = diff >= 0 if f == "rmse_cm" else diff <= 0
            out[f"{f}_p_not_better"] = float(np.mean(worse[np.isfinite(diff)])) if np.isfinite(diff).any() else float("nan")
    return out


#: Figures of "beyond timing" (:func:`residual_headline`).
RESIDUAL = ("residual_pcc_x", "residual_pcc_y", "residual_pcc_z", "residual_pcc_mean", "rmse_ratio_template")


def residual_headline(y_true_by_lift: Sequence, y_pred_by_lift: Sequence, y_template_by_lift: Sequence, *,
                      n_boot: int = 1000, ci: float = 0.95, seed: int = 0, prefix: str = "") -> dict:
    """What a prediction carries beyond a timing template, with bootstrap intervals over lifts.

    The residual PCC per axis is the PCC of (prediction - template) against (truth - template): 0 for
    the template itself, and for any predictor whose deviations from the stereotyped trajectory do not
    follow the hand's. ``rmse_ratio_template`` is the prediction's RMSE over the template's (below 1:
    closer to the hand than timing alone). Keys (with `prefix`): :data:`RESIDUAL`, each with
    ``_lo``/``_hi``.
    """
    t_l = [_as_midpoints("y_true_by_lift", t) for t in y_true_by_lift]
    p_l = [_as_midpoints("y_pred_by_lift", p) for p in y_pred_by_lift]
    m_l = [_as_midpoints("y_template_by_lift", m) for m in y_template_by_lift]
    if not (len(t_l) == len(p_l) == len(m_l)) or not t_l:
        raise ValueError(f"need one array per lift for truth, prediction and template; got {len(t_l)}, "
                         f"{len(p_l)}, {len(m_l)}")
    s_res = _lift_stats([p - m for p, m in zip(p_l, m_l)], [t - m for t, m in zip(t_l, m_l)], 0.0)
    centre = float(np.concatenate(t_l).mean())
    s_pred, s_tmpl = _lift_stats(p_l, t_l, centre), _lift_stats(m_l, t_l, centre)

    def figs(res, pred, tmpl) -> dict:
        fr = _figures(res)
        with np.errstate(all="ignore"):
            ratio = _figures(pred)["rmse_cm"] / _figures(tmpl)["rmse_cm"]
        return {"residual_pcc_x": fr["pcc_x"], "residual_pcc_y": fr["pcc_y"], "residual_pcc_z": fr["pcc_z"],
                "residual_pcc_mean": fr["pcc_mean"], "rmse_ratio_template": ratio}

    point = figs(s_res.sum(0), s_pred.sum(0), s_tmpl.sum(0))
    out = {f"{prefix}{k}": float(v) for k, v in point.items()}
    if n_boot:
        counts = bootstrap_lift_counts(len(t_l), int(n_boot), seed)
        boot = figs(*(np.tensordot(counts, s, axes=1) for s in (s_res, s_pred, s_tmpl)))
        for k, v in boot.items():
            out[f"{prefix}{k}_lo"], out[f"{prefix}{k}_hi"] = _interval(v, ci)
    return out


def per_lift_figures(y_true_by_lift: Sequence, y_pred_by_lift: Sequence) -> dict:
    """Each lift's own figures (lists, one value per lift): ``pcc_mean`` and ``rmse_cm``, for the
    distributions over lifts."""
    s = lift_statistics(y_pred_by_lift, y_true_by_lift)
    f = _figures(s)
    return {"pcc_mean": [float(v) for v in f["pcc_mean"]], "rmse_cm": [float(v) for v in f["rmse_cm"]]}


def timing_headline(y_true_by_lift: Sequence, y_pred_by_lift: Sequence, templates: Mapping[str, Sequence], *,
                    n_boot: int = 1000, ci: float = 0.95, seed: int = 0) -> dict:
    """A decoder's figures against the timing baselines on the same test points.

    Parameters
    ----------
    templates : {"cue": [array per lift], "warped": [array per lift]}
        The timing templates' predictions of the same points (:mod:`bci_learning.timing_baselines`).

    Returns
    -------
    dict
        ``<name>_template_<f>`` (+ ``_lo``/``_hi``): each template's own headline figures; the residual
        figures against each template (:func:`residual_headline`; ``residual_*`` for the cue-locked
        template, ``warped_residual_*`` for the event-warped one); ``minus_cue_<f>_diff`` with its paired
        interval (the decoder minus the cue-locked template, :func:`paired_bootstrap`), for the PCC mean
        and the RMSE; ``per_lift_pcc_mean`` and the cue template's.
    """
    out: dict = {}
    centre = float(np.concatenate([_as_midpoints("y_true_by_lift", t) for t in y_true_by_lift]).mean())
    s_pred = lift_statistics(y_pred_by_lift, y_true_by_lift, centre)
    for name, tmpl in templates.items():
        s_t = lift_statistics(tmpl, y_true_by_lift, centre)
        ft = _figures(s_t.sum(0))
        for k in HEADLINE:
            out[f"{name}_template_{k}"] = float(ft[k])
        if n_boot:
            bt = _figures(np.tensordot(bootstrap_lift_counts(s_t.shape[0], int(n_boot), seed), s_t, axes=1))
            for k in HEADLINE:
                out[f"{name}_template_{k}_lo"], out[f"{name}_template_{k}_hi"] = _interval(bt[k], ci)
        out.update(residual_headline(y_true_by_lift, y_pred_by_lift, tmpl, n_boot=n_boot, ci=ci, seed=seed,
                                     prefix="" if name == "cue" else f"{name}_"))
        pb = paired_bootstrap(s_pred, s_t, n_boot=n_boot, ci=ci, seed=seed, figures=("pcc_mean", "rmse_cm"))
        for k, v in pb.items():
            if k.endswith(("_diff", "_diff_lo", "_diff_hi", "_p_not_better")):
                out[f"minus_{name}_{k}"] = v
    if "cue" in templates and "warped" in templates:  # what the lift's own events explain beyond the cue
        out.update(residual_headline(y_true_by_lift, templates["warped"], templates["cue"], n_boot=n_boot, ci=ci,
                                     seed=seed, prefix="warped_template_"))
    out["per_lift_pcc_mean"] = [float(v) for v in _figures(s_pred)["pcc_mean"]]
    if "cue" in templates:
        s_c = lift_statistics(templates["cue"], y_true_by_lift, centre)
        out["cue_template_per_lift_pcc_mean"] = [float(v) for v in _figures(s_c)["pcc_mean"]]
    return out


def timing_lift_statistics(y_true_by_lift: Sequence, y_pred_by_lift: Sequence, templates: Mapping[str, Sequence],
                           train_mean) -> dict:
    """Per-lift statistics (L, 3, 6) of a decoder and its baselines on the same points, from which any
    pooling of lifts (over split seeds, over leave-one-series-out folds) gives every figure of
    :func:`timing_headline` (:func:`pooled_timing_figures`). Keys: ``model``, ``floor`` (the training
    mean), one per template (``cue``, ``warped``) and ``residual`` (model minus the cue-locked template
    against truth minus it); the truth's centre is 0 (positions in m), so lifts of different sets add."""
    m = np.asarray(train_mean, np.float64).reshape(-1)
    m = midpoint(m) if m.shape == (6,) else m
    t_l = [_as_midpoints("y_true_by_lift", t) for t in y_true_by_lift]
    p_l = [_as_midpoints("y_pred_by_lift", p) for p in y_pred_by_lift]
    out = {"model": _lift_stats(p_l, t_l, 0.0), "floor": _lift_stats([np.broadcast_to(m, t.shape) for t in t_l], t_l, 0.0)}
    for name, tmpl in templates.items():
        out[name] = _lift_stats([_as_midpoints(name, x) for x in tmpl], t_l, 0.0)
    if "cue" in templates:
        c_l = [_as_midpoints("cue", x) for x in templates["cue"]]
        out["residual"] = _lift_stats([p - c for p, c in zip(p_l, c_l)], [t - c for t, c in zip(t_l, c_l)], 0.0)
        f_l = [np.broadcast_to(m, t.shape) for t in t_l]  # the training mean's residual: the residual PCC's floor
        out["floor_residual"] = _lift_stats([f - c for f, c in zip(f_l, c_l)], [t - c for t, c in zip(t_l, c_l)], 0.0)
        if "warped" in templates:  # what the lift's own events add to the cue
            w_l = [_as_midpoints("warped", x) for x in templates["warped"]]
            out["warped_residual"] = _lift_stats([w - c for w, c in zip(w_l, c_l)], [t - c for t, c in zip(t_l, c_l)],
                                                 0.0)
    return out


def pooled_timing_figures(stats: Mapping[str, np.ndarray], *, n_boot: int = 1000, ci: float = 0.95,
                          seed: int = 0) -> dict:
    """Figures of pooled per-lift statistics (:func:`timing_lift_statistics`, the lifts of several
    split seeds or folds concatenated), with intervals over the pooled lifts: for each predictor ``k``
    of `stats` (model, floor, cue, warped) ``k_<f>`` (+ ``_lo``/``_hi``) for f in :data:`HEADLINE`;
    ``residual_pcc_*`` and ``rmse_ratio_template``; ``minus_cue_<f>_diff`` with its paired interval."""
    st = {k: np.asarray(v, np.float64) for k, v in stats.items()}
    n = st["model"].shape[0]
    counts = bootstrap_lift_counts(n, int(n_boot), seed) if n_boot else None
    out: dict = {"n_lifts": n}
    for k, s in st.items():
        if k.endswith("residual"):
            continue
        f = _figures(s.sum(0))
        b = _figures(np.tensordot(counts, s, axes=1)) if counts is not None else None
        for fig in HEADLINE:
            out[f"{k}_{fig}"] = float(f[fig])
            if b is not None:
                out[f"{k}_{fig}_lo"], out[f"{k}_{fig}_hi"] = _interval(b[fig], ci)
    if "residual" in st and "cue" in st:
        def res(sr, sm, sc):
            fr = _figures(sr)
            with np.errstate(all="ignore"):
                ratio = _figures(sm)["rmse_cm"] / _figures(sc)["rmse_cm"]
            return {"residual_pcc_x": fr["pcc_x"], "residual_pcc_y": fr["pcc_y"], "residual_pcc_z": fr["pcc_z"],
                    "residual_pcc_mean": fr["pcc_mean"], "rmse_ratio_template": ratio}

        for k, v in res(st["residual"].sum(0), st["model"].sum(0), st["cue"].sum(0)).items():
            out[k] = float(v)
        if counts is not None:
            boot = res(*(np.tensordot(counts, st[k], axes=1) for k in ("residual", "model", "cue")))
            for k, v in boot.items():
                out[f"{k}_lo"], out[f"{k}_hi"] = _interval(v, ci)
        pb = paired_bootstrap(st["model"], st["cue"], n_boot=n_boot, ci=ci, seed=seed, figures=("pcc_mean", "rmse_cm"))
        out.update({f"minus_cue_{k}": v for k, v in pb.items() if "_diff" in k or k.endswith("_p_not_better")})
    return out


def _corr_from_sums(n, sp, st, spp, stt, spt) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        vp = spp - sp * sp / n
        vt = stt - st * st / n
        cov = spt - sp * st / n
        # a constant prediction (variance at rounding level) carries no correlation: 0
        const = (vp <= 1e-10 * np.maximum(spp, 1e-300)) | (vt <= 1e-10 * np.maximum(stt, 1e-300))
        r = cov / np.sqrt(vp * vt)
    r = np.where(const, 0.0, r)
    return np.where(n >= 2, r, np.nan)


def _figures(stats: np.ndarray) -> dict:
    """Headline figures from summed statistics (..., 3, 6) -> dict of arrays (...)."""
    n, sp, st, spp, stt, spt = (stats[..., k] for k in range(6))
    r = _corr_from_sums(n, sp, st, spp, stt, spt)  # (..., 3)
    sse = spp - 2 * spt + stt  # sum of (p - t)^2 per axis
    with np.errstate(invalid="ignore", divide="ignore"):
        rmse_cm = 100.0 * np.sqrt(np.clip(sse.sum(-1), 0, None) / n.sum(-1))
    concat = _corr_from_sums(n.sum(-1), sp.sum(-1), st.sum(-1), spp.sum(-1), stt.sum(-1), spt.sum(-1))
    return {"pcc_x": r[..., 0], "pcc_y": r[..., 1], "pcc_z": r[..., 2], "pcc_mean": r.mean(-1),
            "rmse_cm": rmse_cm, "pcc_concat_paper": concat}


def headline_point(pred_mid_m, true_mid_m) -> dict:
    """The headline figures (no interval) of one set of midpoints (N, 3), m: a dict of floats."""
    p = _as_midpoints("pred", pred_mid_m)
    t = _as_midpoints("true", true_mid_m)
    if p.shape != t.shape:
        raise ValueError(f"pred has shape {p.shape} but true has shape {t.shape}")
    f = _figures(_lift_stats([p], [t], float(t.mean()) if t.size else 0.0).sum(0))
    return {k: float(v) for k, v in f.items()}


def bootstrap_lift_counts(n_lifts: int, n_boot: int, seed: int = 0) -> np.ndarray:
    """(n_boot, n_lifts) counts: how often each lift is drawn in each resample of the lifts (with replacement)."""
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, n_lifts, size=(int(n_boot), int(n_lifts)))
    counts = np.zeros((int(n_boot), int(n_lifts)))
    np.add.at(counts, (np.repeat(np.arange(int(n_boot)), n_lifts), draws.ravel()), 1.0)
    return counts


def headline_metrics(y_true_by_lift: Sequence, y_pred_by_lift: Sequence, train_mean, *, n_boot: int = 1000,
                     ci: float = 0.95, seed: int = 0) -> dict:
    """Headline figures of a decoder on test lifts, beside the training-mean floor, with bootstrap intervals.

    Parameters
    ----------
    y_true_by_lift, y_pred_by_lift : sequences of arrays, one per test lift
        Recorded and decoded positions, m: (n_i, 6) index then thumb, or (n_i, 3) midpoints.
    train_mean : array (6,) or (3,)
        The training targets' mean, m (the floor predictor's constant output).
    n_boot : int
        Bootstrap resamples of the lifts (0: no intervals).
    ci : float
        Interval level (0.95: the 2.5 and 97.5 percentiles of the resampled figures).
    seed : int
        Seed of the resampling.

    Returns
    -------
    dict
        For each figure ``m`` of :data:`HEADLINE`: ``m``, ``m_lo``, ``m_hi`` (the interval over lifts),
        ``floor_m``, ``floor_m_lo``, ``floor_m_hi`` (the training-mean predictor on the same points);
        ``rmse_cm_gain`` (floor minus model, cm) with ``rmse_cm_gain_lo`` / ``_hi`` (paired resamples);
        ``n_lifts``, ``n_points``, ``n_boot``, ``ci``.
    """
    if len(y_true_by_lift) != len(y_pred_by_lift):
        raise ValueError(f"{len(y_true_by_lift)} lifts of truth but {len(y_pred_by_lift)} of predictions")
    if len(y_true_by_lift) == 0:
        raise ValueError("headline_metrics needs at least one test lift")
    if not 0.0 < float(ci) < 1.0:
        raise ValueError(f"ci must be in (0, 1), got {ci!r}")
    if isinstance(n_boot, bool) or int(n_boot) < 0:
        raise ValueError(f"n_boot must be an integer >= 0, got {n_boot!r}")
    t_l = [_as_midpoints("y_true_by_lift", t) for t in y_true_by_lift]
    p_l = [_as_midpoints("y_pred_by_lift", p) for p in y_pred_by_lift]
    for i, (p, t) in enumerate(zip(p_l, t_l)):
        if p.shape != t.shape:
            raise ValueError(f"lift {i}: prediction shape {p.shape} differs from truth {t.shape}")
    m = np.asarray(train_mean, dtype=np.float64).reshape(-1)
    if m.shape not in ((3,), (6,)):
        raise ValueError(f"train_mean must hold 6 (index then thumb) or 3 (midpoint) values, got {m.shape}")
    m = midpoint(m) if m.shape == (6,) else m
    n_points = int(sum(t.shape[0] for t in t_l))
    if n_points < 2:
        raise ValueError(f"headline_metrics needs at least 2 points, got {n_points}")
    centre = float(np.concatenate(t_l).mean())
    s_model = _lift_stats(p_l, t_l, centre)
    s_floor = _lift_stats([np.broadcast_to(m, t.shape) for t in t_l], t_l, centre)
    out: dict = {"n_lifts": len(t_l), "n_points": n_points, "n_boot": int(n_boot), "ci": float(ci)}
    fm, ff = _figures(s_model.sum(0)), _figures(s_floor.sum(0))
    for k in HEADLINE:
        out[k] = float(fm[k])
        out[f"floor_{k}"] = float(ff[k])
    out["rmse_cm_gain"] = out["floor_rmse_cm"] - out["rmse_cm"]
    if n_boot:
        counts = bootstrap_lift_counts(len(t_l), int(n_boot), seed)
        bm = _figures(np.tensordot(counts, s_model, axes=1))
        bf = _figures(np.tensordot(counts, s_floor, axes=1))
        lo_q, hi_q = 50 * (1 - ci), 100 - 50 * (1 - ci)
        for k in HEADLINE:
            out[f"{k}_lo"], out[f"{k}_hi"] = (float(v) for v in np.nanpercentile(bm[k], [lo_q, hi_q]))
            out[f"floor_{k}_lo"], out[f"floor_{k}_hi"] = (float(v) for v in np.nanpercentile(bf[k], [lo_q, hi_q]))
        gain = bf["rmse_cm"] - bm["rmse_cm"]
        out["rmse_cm_gain_lo"], out["rmse_cm_gain_hi"] = (float(v) for v in np.nanpercentile(gain, [lo_q, hi_q]))
    return out


def format_headline(h: Mapping, *, keys: Sequence[str] = ("pcc_x", "pcc_y", "pcc_z", "pcc_mean", "rmse_cm"),
                    floor: bool = True) -> str:
    """One line of headline figures with their intervals and floors, e.g. for a first-run message:
    ``PCC x 0.25 [0.18, 0.31] ... RMSE 8.2 cm [7.6, 8.9] (training mean: PCC 0, RMSE 8.5 cm)``."""
    parts = []
    for k in keys:
        v = h.get(k, float("nan"))
        fmt = "{:.2f}" if k == "rmse_cm" else "{:.3f}"
        s = f"{HEADLINE_LABELS[k]} {fmt.format(v)}"
        if f"{k}_lo" in h:
            s += f" [{fmt.format(h[k + '_lo'])}, {fmt.format(h[k + '_hi'])}]"
        parts.append(s)
    line = "; ".join(parts)
    if floor:
        line += (f" (training-mean predictor: PCC {h.get('floor_pcc_mean', 0.0):.2f}, RMSE "
                 f"{h.get('floor_rmse_cm', float('nan')):.2f} cm)")
    if "pcc_concat_paper" in h:
        line += (f"; {HEADLINE_LABELS['pcc_concat_paper']} {h['pcc_concat_paper']:.3f} "
                 f"(training mean {h.get('floor_pcc_concat_paper', float('nan')):.3f})")
    if "n_lifts" in h:
        line += f"; {h['n_lifts']} test lifts"
        if "ci" in h and h.get("n_boot"):
            line += f", {100 * h['ci']:.0f} % bootstrap intervals over lifts"
    return line


def point_statistics(pred_mid_m, true_mid_m, centre: float | None = None) -> np.ndarray:
    """Per-point statistics (N, 3, 6) whose sums over any subset give that subset's headline figures
    (:func:`figures_from_statistics`): 1, p, t, p^2, t^2, p t per axis, positions shifted by `centre`
    (default: the mean of `true_mid_m`)."""
    p = _as_midpoints("pred", pred_mid_m)
    t = _as_midpoints("true", true_mid_m)
    if p.shape != t.shape:
        raise ValueError(f"pred has shape {p.shape} but true has shape {t.shape}")
    c = float(t.mean()) if centre is None and t.size else float(centre or 0.0)
    p, t = p - c, t - c
    return np.stack([np.ones_like(p), p, t, p * p, t * t, p * t], axis=-1)


def figures_from_statistics(stats) -> dict:
    """Headline figures (:data:`HEADLINE`) from summed statistics (..., 3, 6): a dict of arrays (...)."""
    return _figures(np.asarray(stats, dtype=np.float64))


def subset_figures(stats: np.ndarray, masks: np.ndarray) -> dict:
    """Headline figures of many subsets at once: ``stats`` (N, 3, 6) from :func:`point_statistics`,
    ``masks`` (D, N) bool or weights -> dict of (D,) arrays."""
    stats = np.asarray(stats, dtype=np.float64)
    masks = np.asarray(masks, dtype=np.float64)
    if masks.ndim != 2 or masks.shape[1] != stats.shape[0]:
        raise ValueError(f"masks must be (D, {stats.shape[0]}), got {masks.shape}")
    summed = (masks @ stats.reshape(stats.shape[0], -1)).reshape(masks.shape[0], 3, 6)
    return _figures(summed)


def run_accuracy(pred_mid_m, true_mid_m, train_mean_mid_m=None) -> dict:
    """Accuracy of a run's decoded (or accepted) midpoints (N, 3), m, for the run report.

    Keys: ``n``, ``pcc_x``, ``pcc_y``, ``pcc_z``, ``pcc_mean_axes`` (the headline), ``rmse_cm``,
    ``pcc_concat_paper`` (also under its old key ``pcc_overall``), and the floor beside them:
    ``floor_rmse_cm`` and ``floor_pcc_concat_paper`` of a constant predictor (PCC 0 per axis), the
    training mean when `train_mean_mid_m` is given, else the recorded mean of these points (the best
    constant, a stricter floor); ``floor`` names which. NaN figures with fewer than 3 points.
    """
    pred = np.asarray(pred_mid_m, float).reshape(-1, 3)
    true = np.asarray(true_mid_m, float).reshape(-1, 3)
    nan = float("nan")
    keys = ("pcc_x", "pcc_y", "pcc_z", "pcc_mean_axes", "rmse_cm", "pcc_concat_paper", "pcc_overall",
            "floor_rmse_cm", "floor_pcc_concat_paper")
    if pred.shape != true.shape:
        raise ValueError(f"pred has shape {pred.shape} but true has shape {true.shape}")
    floor_name = "training mean" if train_mean_mid_m is not None else "recorded mean of these points"
    if len(pred) < 3:
        return {"n": int(len(pred)), **{k: nan for k in keys}, "floor": floor_name}
    h = headline_point(pred, true)
    const = true.mean(axis=0) if train_mean_mid_m is None else np.asarray(train_mean_mid_m, float).reshape(3)
    f = headline_point(np.broadcast_to(const, true.shape), true)
    return {"n": int(len(pred)), "pcc_x": h["pcc_x"], "pcc_y": h["pcc_y"], "pcc_z": h["pcc_z"],
            "pcc_mean_axes": h["pcc_mean"], "rmse_cm": h["rmse_cm"], "pcc_concat_paper": h["pcc_concat_paper"],
            "pcc_overall": h["pcc_concat_paper"], "floor_rmse_cm": f["rmse_cm"],
            "floor_pcc_concat_paper": f["pcc_concat_paper"], "floor": floor_name}
