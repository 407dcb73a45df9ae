"""Gating of decoded points and the calibration of its thresholds on validation lifts.

A point is accepted when the critic's confidence (0..1) clears the threshold of the machine's state;
when the label model puts the point in another state than the machine's (UNRELY), it must clear the
UNRELY threshold as well: an UNRELY point's threshold is ``max(threshold of its state, UNRELY
threshold)``, never lower than its state's. (A single UNRELY threshold that had to stay above every
state's would tie all the states together through the UNRELY points.)

Calibration (``calibrate``) runs on validation points (confidence, machine state, UNRELY flag,
decoded and true midpoint). Starting from "accept everything", it raises one group's threshold at a
time (the five states and UNRELY), always taking the raise that gives the highest midpoint PCC, in
steps of ``step_fraction`` of the points, down to ``min_retained`` of them. Every threshold set met on
the way (plus one global threshold at every step, as a baseline family) is a candidate; the curve
kept is their upper envelope: for every retained fraction, the best PCC of any candidate that keeps at
least that fraction. So the curve never falls when the retained fraction asked for is lowered, and
``CalibrationCurve.select(target)`` re-selects thresholds for any target from the stored curve alone.

Headroom for unseen lifts: the retained fraction varies from lift to lift, so a set of thresholds that
keeps exactly the target on validation keeps less on about half of the possible test sets. With the
points' lifts given, each curve point also stores the standard error of its retained fraction across
validation lifts (``retained_se``), and ``select(target, z=3)`` asks for ``retained - z * se >=
target``, as well as an optional fixed ``margin``. The copilot's default is three standard errors: a
test set as large as the validation set then keeps less than the target with a probability of about
2 % (the difference of two such fractions has a standard deviation of about sqrt(2) se).

PCC here is the headline PCC of the evaluation protocol (docs/design.md): the mean over x, y and z of the
midpoint's per-axis Pearson correlation (``bci_learning.metrics.mean_axis_pcc``, the project's one
PCC). The paper's concatenated PCC is not used for calibration: the offsets between the axes' means
dominate it, so dropping the points of a phase far from the mean (the rest phase) raises it whether
or not the kept points are decoded better. ROS-free, numpy only.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from .states import N_STATES, STATE_NAMES, UNRELY

__all__ = ["Thresholds", "CalibrationCurve", "gate", "point_thresholds", "calibrate", "calibration_pcc",
           "retained_by_state", "N_GROUPS", "GROUP_NAMES", "REJECT_ALL"]

#: Threshold groups: the five states, then UNRELY.
N_GROUPS = N_STATES + 1
GROUP_NAMES: tuple[str, ...] = STATE_NAMES + ("UNRELY",)
#: A threshold above every possible confidence: the group's points are all rejected.
REJECT_ALL = 1.0 + 1e-6


def calibration_pcc(pred_m: np.ndarray, true_m: np.ndarray) -> float:
    """The headline PCC of two (N, 3) midpoint arrays: the mean of the per-axis PCCs
    (``bci_learning.metrics.mean_axis_pcc``); NaN with fewer than 3 points."""
    from bci_learning.metrics import mean_axis_pcc

    pred_m = np.asarray(pred_m, dtype=np.float64)
    true_m = np.asarray(true_m, dtype=np.float64)
    if pred_m.shape != true_m.shape or pred_m.ndim != 2:
        raise ValueError(f"pred_m and true_m must have one shape (N, 3), got {pred_m.shape} and {true_m.shape}")
    return mean_axis_pcc(pred_m, true_m, min_points=3)


@dataclass
class Thresholds:
    """Per-state thresholds and the UNRELY threshold (confidence units, 0..1; above 1 rejects all).

    Attributes
    ----------
    per_state : numpy.ndarray of shape (5,)
        Threshold for SEARCHING..RETURNING.
    unrely : float
        Threshold for points whose classifier state differs from the machine's.
    """

    per_state: np.ndarray
    unrely: float

    def __post_init__(self):
        self.per_state = np.asarray(self.per_state, dtype=np.float64).reshape(-1)
        if self.per_state.shape != (N_STATES,) or not np.all(np.isfinite(self.per_state)):
            raise ValueError(f"per_state must hold {N_STATES} finite thresholds, got {self.per_state!r}")
        self.unrely = float(self.unrely)
        if not math.isfinite(self.unrely):
            raise ValueError(f"unrely threshold must be finite, got {self.unrely!r}")

    @classmethod
    def accept_all(cls) -> "Thresholds":
        return cls(np.zeros(N_STATES), 0.0)

    @classmethod
    def from_vector(cls, v: Sequence[float]) -> "Thresholds":
        v = np.asarray(v, dtype=np.float64).reshape(-1)
        if v.shape != (N_GROUPS,):
            raise ValueError(f"a threshold vector has {N_GROUPS} values (5 states, UNRELY), got {v.shape}")
        return cls(v[:N_STATES], float(v[N_STATES]))

    def vector(self) -> np.ndarray:
        return np.concatenate([self.per_state, [self.unrely]])

    def to_dict(self) -> dict:
        d = {n: float(t) for n, t in zip(STATE_NAMES, self.per_state)}
        d["UNRELY"] = float(self.unrely)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Thresholds":
        try:
            return cls([float(d[n]) for n in STATE_NAMES], float(d["UNRELY"]))
        except KeyError as e:
            raise ValueError(f"thresholds lack {e.args[0]!r}; expected keys {list(GROUP_NAMES)}") from e

    def for_point(self, state: int, unrely: bool) -> float:
        """Threshold that applies to one point (see the module docstring)."""
        t = float(self.per_state[int(state)])
        return max(t, self.unrely) if unrely else t


def _groups(state: np.ndarray, unrely: np.ndarray) -> np.ndarray:
    state = np.asarray(state, dtype=np.int64).reshape(-1)
    unrely = np.asarray(unrely, dtype=bool).reshape(-1)
    if state.shape != unrely.shape:
        raise ValueError(f"state and unrely must have one length, got {state.shape} and {unrely.shape}")
    if state.size and (state.min() < 0 or state.max() >= N_STATES):
        raise ValueError(f"state ids must be 0..{N_STATES - 1}, got {state.min()}..{state.max()}")
    return np.where(unrely, UNRELY, state)


def point_thresholds(state: np.ndarray, unrely: np.ndarray, thresholds: Thresholds) -> np.ndarray:
    """Threshold applying to each point (N,): its state's, or max(its state's, UNRELY's) when UNRELY."""
    return _point_thresholds(thresholds.vector(), np.asarray(state, np.int64).reshape(-1), _groups(state, unrely))


def _point_thresholds(thr_vec: np.ndarray, state: np.ndarray, groups: np.ndarray) -> np.ndarray:
    t = thr_vec[state]
    u = groups == UNRELY
    t[u] = np.maximum(t[u], thr_vec[UNRELY])
    return t


def gate(confidence: np.ndarray, state: np.ndarray, unrely: np.ndarray, thresholds: Thresholds) -> np.ndarray:
    """Accept (True) each point whose confidence clears its threshold.

    Parameters
    ----------
    confidence : (N,) float, the critic's confidence 0..1
    state : (N,) int, the machine's state per point (SEARCHING..RETURNING)
    unrely : (N,) bool, True where the classifier's state differs from the machine's
    thresholds : Thresholds

    Returns
    -------
    numpy.ndarray (N,) bool
    """
    confidence = np.asarray(confidence, dtype=np.float64).reshape(-1)
    thr = point_thresholds(state, unrely, thresholds)
    if confidence.shape != thr.shape:
        raise ValueError(f"confidence has {confidence.shape[0]} points, state/unrely {thr.shape[0]}")
    return confidence >= thr


def retained_by_state(accepted: np.ndarray, state: np.ndarray, unrely: np.ndarray) -> dict[str, dict]:
    """Retained fraction per group (five states by the machine's state, then UNRELY points)."""
    g = _groups(state, unrely)
    accepted = np.asarray(accepted, dtype=bool)
    out = {}
    for k, name in enumerate(GROUP_NAMES):
        m = g == k
        n = int(m.sum())
        out[name] = {"points": n, "accepted": int(accepted[m].sum()),
                     "retained_fraction": float(accepted[m].mean()) if n else float("nan")}
    return out


@dataclass
class CalibrationCurve:
    """Best validation PCC against retained fraction, with the thresholds that reach each point.

    Attributes
    ----------
    retained : (K,) float, decreasing retained fractions
    pcc : (K,) float, PCC at each (non-decreasing as retained falls)
    thresholds : (K, 6) float, the threshold vector (5 states, UNRELY) of each point
    ungated_pcc : float, PCC with every point accepted
    n_points : int, validation points it was fitted on
    path_retained, path_pcc : (M,) float, the greedy path as walked (for plotting)
    retained_se : (K,) float or None, standard error of each retained fraction across validation lifts
    n_lifts : int, validation lifts (0 when unknown)
    """

    retained: np.ndarray
    pcc: np.ndarray
    thresholds: np.ndarray
    ungated_pcc: float
    n_points: int
    path_retained: np.ndarray | None = None
    path_pcc: np.ndarray | None = None
    retained_se: np.ndarray | None = None
    n_lifts: int = 0

    def select(self, target_retained_fraction: float, margin: float = 0.0, z: float = 0.0
               ) -> tuple[Thresholds, float, float]:
        """Thresholds that maximise validation PCC while keeping at least the target on validation.

        Parameters
        ----------
        target_retained_fraction : float in (0, 1]
        margin : float
            Fixed headroom: keep at least ``target + margin``.
        z : float
            Headroom in standard errors across validation lifts: ``retained - z * retained_se`` must
            reach ``target + margin`` (ignored when the curve has no ``retained_se``).

        Returns
        -------
        (Thresholds, retained fraction on validation, PCC on validation)
        """
        t = float(target_retained_fraction)
        if not (0.0 < t <= 1.0):
            raise ValueError(f"target_retained_fraction must be in (0, 1], got {target_retained_fraction!r}")
        if not (0.0 <= margin < 1.0):
            raise ValueError(f"margin must be in [0, 1), got {margin!r}")
        if not (0.0 <= z <= 10.0):
            raise ValueError(f"z must be in [0, 10] standard errors, got {z!r}")
        need = min(1.0, t + margin)
        low = self.retained if self.retained_se is None else self.retained - z * self.retained_se
        ok = np.flatnonzero(low >= need - 1e-12)
        if ok.size == 0:  # the accept-all point always qualifies
            ok = np.array([0])
        best = ok[np.argmax(np.where(np.isfinite(self.pcc[ok]), self.pcc[ok], -np.inf))]
        return Thresholds.from_vector(self.thresholds[best]), float(self.retained[best]), float(self.pcc[best])

    def to_dict(self) -> dict:
        d = {"retained": self.retained.tolist(), "pcc": self.pcc.tolist(),
             "thresholds": self.thresholds.tolist(), "groups": list(GROUP_NAMES),
             "ungated_pcc": self.ungated_pcc, "n_points": self.n_points}
        if self.path_retained is not None:
            d["path_retained"] = self.path_retained.tolist()
            d["path_pcc"] = self.path_pcc.tolist()
        if self.retained_se is not None:
            d["retained_se"] = self.retained_se.tolist()
        d["n_lifts"] = self.n_lifts
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "CalibrationCurve":
        try:
            c = cls(np.asarray(d["retained"], float), np.asarray(d["pcc"], float),
                    np.asarray(d["thresholds"], float).reshape(-1, N_GROUPS), float(d["ungated_pcc"]),
                    int(d["n_points"]),
                    np.asarray(d["path_retained"], float) if "path_retained" in d else None,
                    np.asarray(d["path_pcc"], float) if "path_pcc" in d else None,
                    np.asarray(d["retained_se"], float) if d.get("retained_se") is not None else None,
                    int(d.get("n_lifts", 0)))
        except KeyError as e:
            raise ValueError(f"calibration curve lacks field {e.args[0]!r}") from e
        if not (c.retained.shape == c.pcc.shape and c.thresholds.shape[0] == c.retained.shape[0]
                and c.retained.size > 0):
            raise ValueError(f"calibration curve fields disagree in length: retained {c.retained.shape}, "
                             f"pcc {c.pcc.shape}, thresholds {c.thresholds.shape}")
        return c

    def plot(self, path: str | Path, *, test_points: Sequence[tuple[float, float]] | None = None,
             selected: tuple[float, float] | None = None, target: float | None = None,
             title: str = "Copilot calibration: PCC against retained fraction") -> Path:
        """Draw the curve as PNG; optionally the same thresholds' (retained, PCC) on test lifts."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig, ax = plt.subplots(figsize=(7.5, 5))
        if self.path_retained is not None:
            ax.plot(self.path_retained, self.path_pcc, color="#9bb7d4", lw=1, label="greedy path (validation)")
        ax.step(self.retained, self.pcc, where="post", color="#1a4d8f", lw=2,
                label="best PCC at >= retained (validation)")
        if test_points:
            tp = np.asarray(test_points, dtype=float)
            ax.plot(tp[:, 0], tp[:, 1], "o-", ms=3, color="#c0392b", lw=1, label="same thresholds on test lifts")
        ax.axhline(self.ungated_pcc, color="#777777", ls=":", label=f"ungated (validation) {self.ungated_pcc:.3f}")
        if target is not None:
            ax.axvline(target, color="#2e7d32", ls="--", lw=1, label=f"target retained {target:.2f}")
        if selected is not None:
            ax.plot([selected[0]], [selected[1]], "*", ms=14, color="#2e7d32", label="selected (validation)")
        ax.set_xlabel("retained fraction of decoded points")
        ax.set_ylabel("midpoint PCC (mean of x, y, z)")
        ax.set_xlim(0, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower left")
        ax.set_title(title)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return path


def _envelope(cands_r: np.ndarray, cands_p: np.ndarray, cands_t: np.ndarray):
    """Upper envelope: keep candidates whose PCC beats every candidate retaining more points."""
    order = np.lexsort((-np.nan_to_num(cands_p, nan=-np.inf), -cands_r))  # retained desc, then pcc desc
    keep = []
    best = -np.inf
    for i in order:
        p = cands_p[i]
        if np.isfinite(p) and p > best + 1e-12:
            keep.append(i)
            best = p
        elif not keep:  # the accept-all point stays first even when its PCC is NaN
            keep.append(i)
    keep = np.asarray(keep)
    return cands_r[keep], cands_p[keep], cands_t[keep]


#: Scores the calibration can maximise: the headline PCC (default) or the paper's concatenated PCC
#: (kept to show what calibrating on it does).
OBJECTIVES = ("pcc_mean", "pcc_concat_paper")


def _objective(name: str):
    if name == "pcc_mean":
        return calibration_pcc
    if name == "pcc_concat_paper":
        from bci_learning.metrics import concatenated_pcc

        return lambda p, t: concatenated_pcc(p, t) if p.shape[0] >= 3 else float("nan")
    raise ValueError(f"objective must be one of {OBJECTIVES}, got {name!r}")


@dataclass
class _CalibrationPoints:
    """Validation points of a calibration, checked: confidence (N,), state (N,), group (N,: the
    agreeing points by state, then UNRELY), decoded and true midpoints (N, 3) m."""

    confidence: np.ndarray
    state: np.ndarray
    group: np.ndarray
    pred_mid_m: np.ndarray
    true_mid_m: np.ndarray

    @property
    def n(self) -> int:
        return int(self.confidence.shape[0])

    def accepted(self, thr_vec: np.ndarray) -> np.ndarray:
        """Which points clear the thresholds ``thr_vec`` (one per group)."""
        return self.confidence >= _point_thresholds(thr_vec, self.state, self.group)


def _calibration_points(confidence, state, unrely, pred_mid_m, true_mid_m) -> _CalibrationPoints:
    """The points as float64/int64 arrays, their shapes and finiteness checked (ValueError)."""
    conf = np.asarray(confidence, dtype=np.float64).reshape(-1)
    groups = _groups(state, unrely)
    pred = np.asarray(pred_mid_m, dtype=np.float64)
    true = np.asarray(true_mid_m, dtype=np.float64)
    n = conf.shape[0]
    if groups.shape[0] != n or pred.shape != (n, 3) or true.shape != (n, 3):
        raise ValueError(f"calibrate needs N points everywhere: confidence {conf.shape}, state/unrely "
                         f"{groups.shape}, pred {pred.shape}, true {true.shape} (expected (N, 3))")
    if n < 10:
        raise ValueError(f"calibrate needs at least 10 validation points, got {n}")
    if not np.all(np.isfinite(conf)) or not np.all(np.isfinite(pred)) or not np.all(np.isfinite(true)):
        raise ValueError("calibrate needs finite confidence, pred_mid_m and true_mid_m")
    return _CalibrationPoints(conf, np.asarray(state, np.int64).reshape(-1), groups, pred, true)


def _check_calibration_settings(min_retained: float, step_fraction: float, min_state_retained: float) -> None:
    """ValueError naming the first of :func:`calibrate`'s settings out of its range."""
    if not (0.0 < min_retained < 1.0):
        raise ValueError(f"min_retained must be in (0, 1), got {min_retained!r}")
    if not (0.0 < step_fraction <= 0.2):
        raise ValueError(f"step_fraction must be in (0, 0.2], got {step_fraction!r}")
    if not (0.0 <= min_state_retained <= 1.0):
        raise ValueError(f"min_state_retained must be in [0, 1], got {min_state_retained!r}")


class _GroupConfidences:
    """Per group (agreeing points by state, then the UNRELY points), confidences sorted ascending; a
    group's threshold sits between its last dropped and its first kept point (or at REJECT_ALL when
    all are dropped, 0 when none is). A state's group drops at most ``1 - min_state_retained`` of its
    points (``max_drop``); UNRELY may drop all."""

    def __init__(self, points: _CalibrationPoints, min_state_retained: float):
        self.sorted_conf = [np.sort(points.confidence[points.group == g]) for g in range(N_GROUPS)]
        self.sizes = np.array([s.size for s in self.sorted_conf])
        self.max_drop = np.array([self.sizes[g] if g == UNRELY
                                  else int(np.floor((1.0 - min_state_retained) * self.sizes[g]))
                                  for g in range(N_GROUPS)])

    def threshold_dropping(self, g: int, k: int) -> float:
        """The threshold of group ``g`` that drops its ``k`` least confident points."""
        s = self.sorted_conf[g]
        if k <= 0:
            return 0.0
        if k >= s.size:
            return REJECT_ALL
        return 0.5 * (s[k - 1] + s[k])

    def n_below(self, g: int, t: float) -> int:
        """Points of group ``g`` that threshold ``t`` drops."""
        return int(np.searchsorted(self.sorted_conf[g], t, side="left"))

    def caps(self) -> np.ndarray:
        """The highest threshold of each group (its ``max_drop`` dropped)."""
        return np.array([self.threshold_dropping(g, self.max_drop[g]) if self.max_drop[g] < self.sizes[g]
                         else REJECT_ALL for g in range(N_GROUPS)])


@dataclass
class _Candidates:
    """Every threshold vector evaluated, with its retained fraction and score, in order."""

    retained: list = field(default_factory=list)
    score: list = field(default_factory=list)
    thresholds: list = field(default_factory=list)

    def add(self, retained: float, score: float, thr_vec: np.ndarray) -> None:
        self.retained.append(retained)
        self.score.append(score)
        self.thresholds.append(thr_vec)


def _greedy_path(evaluate: Callable, groups: _GroupConfidences, candidates: _Candidates, *, step: int,
                 min_retained: float, n_steps: int, progress: bool) -> tuple[list, list]:
    """From accepting every point, raise at each step the one group's threshold (by ``step`` points)
    that scores best, until ``min_retained`` or no group can drop more; every try is a candidate.

    Returns the path's retained fractions and scores, the ungated point first."""
    thr = np.zeros(N_GROUPS)
    r0, p0 = evaluate(thr)
    candidates.add(r0, p0, thr.copy())
    path_r, path_p = [r0], [p0]
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=n_steps, desc="calibrating thresholds", unit="step")
    retained = r0
    while retained > min_retained:
        best = None
        for g in range(N_GROUPS):
            k_now = groups.n_below(g, thr[g])
            if k_now >= groups.max_drop[g]:
                continue
            t_new = thr.copy()
            t_new[g] = groups.threshold_dropping(g, min(groups.max_drop[g], k_now + step))
            r, p = evaluate(t_new)
            candidates.add(r, p, t_new)
            score = p if np.isfinite(p) else -np.inf
            if best is None or score > best[0]:
                best = (score, t_new, r, p)
        if best is None:
            break
        thr = best[1]
        retained = best[2]
        path_r.append(best[2])
        path_p.append(best[3])
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return path_r, path_p


def _add_global_thresholds(evaluate: Callable, points: _CalibrationPoints, groups: _GroupConfidences,
                           candidates: _Candidates, *, min_retained: float, n_steps: int) -> None:
    """The baseline family: one global threshold for every group (each state's capped as above)."""
    cap = groups.caps()
    for q in np.linspace(0.0, 1.0 - min_retained, max(2, n_steps + 1)):
        t = float(np.quantile(points.confidence, q)) if q > 0 else 0.0
        tv = np.minimum(np.full(N_GROUPS, t), cap)
        r, p = evaluate(tv)
        candidates.add(r, p, tv)


def _retained_se(points: _CalibrationPoints, thresholds: np.ndarray, lift_index
                 ) -> tuple[np.ndarray | None, int]:
    """Standard error across lifts of the retained fraction of each threshold vector (None with
    fewer than 2 lifts or no ``lift_index``), and the number of lifts."""
    if lift_index is None:
        return None, 0
    n = points.n
    lift_index = np.asarray(lift_index).reshape(-1)
    if lift_index.shape != (n,):
        raise ValueError(f"lift_index must give one lift per point ({n}), got shape {lift_index.shape}")
    lifts, inv = np.unique(lift_index, return_inverse=True)
    n_lifts = int(lifts.size)
    if n_lifts < 2:
        return None, n_lifts
    counts = np.bincount(inv, minlength=n_lifts)
    se = np.zeros(thresholds.shape[0])
    for k, tv in enumerate(thresholds):
        per_lift = np.bincount(inv, weights=points.accepted(tv), minlength=n_lifts) / counts
        se[k] = per_lift.std(ddof=1) / np.sqrt(n_lifts)
    return se, n_lifts


def calibrate(confidence: np.ndarray, state: np.ndarray, unrely: np.ndarray, pred_mid_m: np.ndarray,
              true_mid_m: np.ndarray, *, lift_index: np.ndarray | None = None, min_retained: float = 0.2,
              min_state_retained: float = 0.25, step_fraction: float = 0.005,
              progress: bool = False, objective: str = "pcc_mean") -> CalibrationCurve:
    """Calibrate the gating thresholds on validation points (see the module docstring).

    Parameters
    ----------
    confidence : (N,) float, critic confidence 0..1
    state : (N,) int, the machine's state per point
    unrely : (N,) bool, the classifier disagrees with the machine
    pred_mid_m, true_mid_m : (N, 3) float, decoded and true midpoint (m)
    lift_index : (N,) int, optional
        Which validation lift each point comes from, for the standard error of the retained
        fraction across lifts (``retained_se``).
    min_retained : float
        Lowest retained fraction explored (0..1).
    min_state_retained : float
        No state's threshold rises above the point where it would keep less than this fraction of
        that state's (agreeing) validation points: the copilot never mutes a whole phase of the task,
        and a group's share on new lifts cannot swing the retained fraction by more than it keeps.
        UNRELY points may all be rejected.
    step_fraction : float
        Fraction of the points dropped per greedy step.
    progress : bool
        Show a progress bar.
    objective : {'pcc_mean', 'pcc_concat_paper'}
        The score maximised: the headline PCC (mean of the axes; default) or the paper's
        concatenated PCC, which rewards dropping a phase far from the axes' means.

    Returns
    -------
    CalibrationCurve
    """
    score_fn = _objective(objective)
    points = _calibration_points(confidence, state, unrely, pred_mid_m, true_mid_m)
    n = points.n
    _check_calibration_settings(min_retained, step_fraction, min_state_retained)
    groups = _GroupConfidences(points, min_state_retained)

    def evaluate(thr_vec: np.ndarray) -> tuple[float, float]:
        m = points.accepted(thr_vec)
        r = float(m.mean())
        return r, score_fn(points.pred_mid_m[m], points.true_mid_m[m]) if m.sum() >= 3 else float("nan")

    step = max(1, int(round(step_fraction * n)))
    n_steps = int(math.ceil((1.0 - min_retained) * n / step))
    candidates = _Candidates()
    path_r, path_p = _greedy_path(evaluate, groups, candidates, step=step, min_retained=min_retained,
                                  n_steps=n_steps, progress=progress)
    _add_global_thresholds(evaluate, points, groups, candidates, min_retained=min_retained, n_steps=n_steps)
    R, P, T = _envelope(np.asarray(candidates.retained), np.asarray(candidates.score),
                        np.asarray(candidates.thresholds))
    se, n_lifts = _retained_se(points, T, lift_index)
    return CalibrationCurve(retained=R, pcc=P, thresholds=T, ungated_pcc=float(path_p[0]), n_points=int(n),
                            path_retained=np.asarray(path_r), path_pcc=np.asarray(path_p), retained_se=se,
                            n_lifts=n_lifts)


def curve_json(curve: CalibrationCurve) -> str:
    """The curve as JSON text."""
    return json.dumps(curve.to_dict())
