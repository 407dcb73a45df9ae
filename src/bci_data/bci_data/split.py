"""Splits by lift, and the check that no sample lies in two sets (ROS-free).

Protocol (docs/design.md): per participant, a seeded shuffle of the lifts, ``n_val`` (30) for validation,
``n_test`` (30) for test, the rest for training (:func:`split_lifts`); leave-one-series-out
(:func:`leave_one_series_out`) is the stricter protocol beside it: one whole series is the test set,
so no lift of the test set was recorded between training lifts.

A split of lifts is a split of samples because each sample of a series belongs to one lift only
(``bci_data.series``: the lifts' records are their owned samples) and windows are cut inside one
lift's records. :func:`window_sample_sets` and :func:`shared_sample_fractions` measure it: the series
samples that each set's windows read (inputs) and score (targets), and the fraction of one set's
samples that another set also uses.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

__all__ = ["Split", "split_lifts", "leave_one_series_out", "lift_key", "parse_lift_key", "window_sample_sets",
           "shared_sample_fractions"]


def lift_key(key) -> str:
    """'P1-S2-L3' for (1, 2, 3)."""
    p, s, lift = key
    return f"P{p}-S{s}-L{lift}"


def parse_lift_key(s: str) -> tuple[int, int, int]:
    """(1, 2, 3) for 'P1-S2-L3'."""
    try:
        p, se, lift = s.split("-")
        return (int(p[1:]), int(se[1:]), int(lift[1:]))
    except (ValueError, AttributeError):
        raise ValueError(f"lift key {s!r} is not of the form 'P1-S2-L3'") from None


@dataclass
class Split:
    """Lift keys ``(participant, series, lift)`` of each part, and how they were chosen."""

    train: list
    val: list
    test: list
    seed: int = 0
    protocol: str = "lifts"

    def to_dict(self) -> dict:
        return {"seed": self.seed, "protocol": self.protocol, "train": [lift_key(k) for k in self.train],
                "val": [lift_key(k) for k in self.val], "test": [lift_key(k) for k in self.test]}

    parse_key = staticmethod(parse_lift_key)

    @classmethod
    def from_dict(cls, d: dict) -> "Split":
        return cls([parse_lift_key(k) for k in d["train"]], [parse_lift_key(k) for k in d["val"]],
                   [parse_lift_key(k) for k in d["test"]], int(d.get("seed", 0)), str(d.get("protocol", "lifts")))

    def sets(self) -> dict:
        return {"train": list(self.train), "val": list(self.val), "test": list(self.test)}


def _keys(keys: Iterable) -> list[tuple[int, int, int]]:
    out = [k.key if hasattr(k, "key") else tuple(int(v) for v in k) for k in keys]
    if len(set(out)) != len(out):
        raise ValueError("lift keys must be unique")
    return out


def _check_count(name: str, v) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
        raise ValueError(f"{name} must be an integer >= 0, got {v!r}")
    return int(v)


def split_lifts(keys: Iterable, *, n_val: int = 30, n_test: int = 30, seed: int = 0) -> Split:
    """The per-participant split: a seeded shuffle of each participant's lifts, `n_val` for validation,
    `n_test` for test, the rest for training.

    Parameters
    ----------
    keys : iterable of (participant, series, lift) tuples (or records with ``.key``)
    n_val, n_test : int
        Lifts per participant for validation and test (30 and 30 in the protocol; smaller for tiny
        datasets). At least one lift per participant must remain for training.
    seed : int
    """
    keys = _keys(keys)
    n_val, n_test = _check_count("n_val", n_val), _check_count("n_test", n_test)
    by_p: dict[int, list] = {}
    for k in sorted(keys):
        by_p.setdefault(k[0], []).append(k)
    train, val, test = [], [], []
    for p, ks in sorted(by_p.items()):
        if len(ks) < n_val + n_test + 1:
            raise ValueError(f"participant {p} has {len(ks)} lifts; n_val={n_val} + n_test={n_test} leaves "
                             "none for training")
        order = np.random.default_rng([seed, p]).permutation(len(ks))
        sh = [ks[i] for i in order]
        val += sorted(sh[:n_val])
        test += sorted(sh[n_val:n_val + n_test])
        train += sorted(sh[n_val + n_test:])
    return Split(train, val, test, int(seed))


def leave_one_series_out(keys: Iterable, test_series: int, *, n_val: int = 30, seed: int = 0) -> Split:
    """Leave-one-series-out: every lift of ``test_series`` is a test lift; of the other series' lifts,
    a seeded `n_val` per participant validate and the rest train.

    Raises
    ------
    ValueError
        When no lift is in ``test_series``, or the other series leave no training lift.
    """
    keys = _keys(keys)
    n_val = _check_count("n_val", n_val)
    test = sorted(k for k in keys if k[1] == int(test_series))
    if not test:
        raise ValueError(f"no lift in series {test_series}; series present: {sorted({k[1] for k in keys})}")
    rest = split_lifts([k for k in keys if k[1] != int(test_series)], n_val=n_val, n_test=0, seed=seed)
    return Split(rest.train, rest.val, test, int(seed), protocol=f"leave-one-series-out (series {int(test_series)})")


def window_sample_sets(records: Sequence, *, window: int, delay_samples: int, step: int) -> tuple[set, set]:
    """The series samples the scheduled windows of ``records`` read and score.

    Windows are those of ``bci_data.windows.window_last_samples`` inside each record, on the series'
    sample index (``record.series_start``), as the decoder's training cuts them.

    Returns
    -------
    inputs, targets : set of (participant, series, series_sample)
    """
    from bci_data.windows import window_last_samples

    inputs, targets = set(), set()
    for r in records:
        n = int(r.n_samples)
        start = int(getattr(r, "series_start", 0))
        last = window_last_samples(n, window=window, step=step, first_sample=start, limit=n - delay_samples)
        if last.size == 0:
            continue
        p, s = int(r.participant), int(r.series)
        covered = np.zeros(n, bool)
        for last_sample in last:
            covered[last_sample - window + 1:last_sample + 1] = True
        inputs.update((p, s, start + int(i)) for i in np.flatnonzero(covered))
        targets.update((p, s, start + int(t)) for t in last + delay_samples)
    return inputs, targets


def shared_sample_fractions(records_by_set: dict, *, window: int, delay_samples: int, step: int) -> dict:
    """For each pair of sets, the fraction of the first set's input and target samples the second uses.

    Parameters
    ----------
    records_by_set : dict name -> sequence of records (``n_samples``, ``series_start``, ``participant``,
        ``series``)

    Returns
    -------
    dict "test|train" -> {"inputs": fraction of test's input samples that train's windows also use
    (as input or target), "targets": the same for test's target samples}
    """
    sets = {name: window_sample_sets(recs, window=window, delay_samples=delay_samples, step=step)
            for name, recs in records_by_set.items()}
    out = {}
    for a, (ia, ta) in sets.items():
        for b, (ib, tb) in sets.items():
            if a == b:
                continue
            used_b = ib | tb
            out[f"{a}|{b}"] = {"inputs": len(ia & used_b) / max(1, len(ia)),
                               "targets": len(ta & used_b) / max(1, len(ta))}
    return out
