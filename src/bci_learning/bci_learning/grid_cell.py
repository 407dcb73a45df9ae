"""One cell of the experiment grid: load its data, train, evaluate. The grid's only link to the data
layer, training and the evaluation protocol.

:mod:`bci_learning.grid` expands, schedules, stores and tabulates cells and knows nothing of how a
cell is computed; everything it needs from the rest of the project goes through the few functions
here, so a change of the data layer or of the evaluation protocol is rewired in this file alone:

- :func:`dataset_root` -- the dataset folder of a grid (a WAY-EEG-GAL folder, or a stand-in generated
  for the participants and series the grid names);
- :func:`participant_series` -- the series a participant has (leave-one-series-out cells);
- :func:`data_fingerprint` -- a digest of a participant's files (cells are keyed by it);
- :func:`prepare_participant` -- a participant's preprocessed lifts, computed once per participant,
  filter settings and data fingerprint, and kept in a cache on disk;
- :func:`run_cell` -- train one configuration and score it on its test lifts;
- :data:`HEADLINE` -- the figures the grid prints and tabulates first, each beside its floor.

It calls :func:`bci_data.series.load_lifts` (each lift its owned samples of the continuously filtered
series, so no sample lies in two sets), :func:`bci_data.split.split_lifts`, :func:`bci_learning.training.train_decoder`,
:func:`~bci_learning.training.evaluate_records` and :func:`~bci_learning.training.mean_predictor_on`,
and computes here what :mod:`bci_learning.metrics` does not yet give: the training-mean floor beside
each per-axis figure and a 95 % bootstrap interval over the test lifts.

A cell is a flat dict of JSON values (see :data:`CELL_FIELDS`); its result is a flat dict of numbers
and short strings.
"""
from __future__ import annotations

import hashlib
import json
import os
import pickle
import time
from dataclasses import replace
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from bci_data.files import file_lock as _file_lock
from bci_data.kinematics import midpoint

__all__ = ["ADAPTER_VERSION", "CELL_FIELDS", "MODALITIES", "SCOPES", "PROTOCOLS", "MODELS", "ABLATIONS",
           "HEADLINE", "dataset_root", "participant_series", "data_fingerprint", "prepare_participant",
           "cell_participants", "check_cell", "run_cell", "bootstrap_over_lifts"]

#: Bump when what a cell computes changes meaning (protocol, metrics): cells stored under another
#: version are not taken as finished.
ADAPTER_VERSION = "2"

MODALITIES = ("eeg", "emg", "eeg+emg")
SCOPES = ("within", "cross")
#: lifts: a seeded shuffle of the participant's lifts (n_val validation, n_test test);
#: loso: leave one series out (its lifts are the test set; n_val validation lifts from the others).
PROTOCOLS = ("lifts", "loso")
MODELS = ("cnn_attention", "paper", "eegnet", "deepconvnet", "eegtcnet", "transformer", "ridge")
#: Ablations of the CNN-attention network: label -> build_model overrides.
ABLATIONS = {
    "full": {},
    "no_se": {"use_se": False},
    "no_attention": {"use_attention": False},
    "single_kernel": {"branch_kernels": [7]},
}

#: Every field of a cell, with its default (the grid fills what a grid file leaves out).
CELL_FIELDS: dict = {
    "scope": "within",            # within: train and test on one participant; cross: train on others
    "participant": 1,             # the participant tested on
    "train_participants": [],     # cross: the participants trained on
    "protocol": "lifts",          # within: lifts or loso; cross: lifts (all lifts of `participant`)
    "test_series": 0,             # loso: the series held out
    "model": "cnn_attention",
    "model_options": {},          # build_model (or ridge) keyword overrides, on top of the ablation's
    "modality": "eeg",
    "window": 250,                # samples at the EEG rate
    "delay_ms": 200.0,            # target delay after the window's last sample
    "ablation": "full",
    "split_seed": 0,
    "seed": 0,                    # training seed
    "epochs": 30,
    "patience": 5,
    "batch_size": 64,
    "lr": 1e-3,
    "weight_decay": 1e-4,
    "step": 50,                   # hop between windows, samples
    "n_val": 30,
    "n_test": 30,
    "max_time_s": None,           # training budget per cell, s (None: no budget)
    "evals_per_epoch": 1,
    "n_boot": 1000,               # bootstrap resamples of the test lifts
}

#: (figure, its floor, unit) printed for every finished cell and put first in the tables.
HEADLINE = (
    ("pcc_x", "floor_pcc_x", ""), ("pcc_y", "floor_pcc_y", ""), ("pcc_z", "floor_pcc_z", ""),
    ("pcc_mean_axis", "floor_pcc_mean_axis", ""), ("rmse_cm", "floor_rmse_cm", "cm"),
    ("residual_pcc_mean", "cue_template_pcc_mean", ""),
)

_AXES = ("x", "y", "z")
#: The timing baselines' figures (bci_learning.timing_baselines) kept in a cell's result.
_TIMING_KEYS = ("cue_template_", "warped_template_", "residual_pcc_", "rmse_ratio_template", "minus_cue_")


def _cache_base(cache_dir=None) -> Path:
    return Path(cache_dir or os.environ.get("BCI_CACHE_DIR") or "~/.cache/bci_copilot").expanduser()


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_bytes(data)
    os.replace(tmp, path)


# --------------------------------------------------------------------------------------------- data

def dataset_root(data, participants: Sequence[int], *, standin_series: Sequence[int] = (1, 2, 3),
                 standin_seed: int = 0, standin_lifts: int = 0, cache_dir=None, progress: bool = True) -> Path:
    """The dataset folder of a grid.

    Parameters
    ----------
    data : str or Path
        A WAY-EEG-GAL folder (P1/ .. as distributed), or ``'standin'``: the synthetic stand-in,
        generated once for `participants` and `standin_series` under ``$BCI_CACHE_DIR/grid-standin/``.
    participants : sequence of int
        Every participant the grid uses (stand-in only).
    standin_series, standin_seed : stand-in only
    standin_lifts : int
        Stand-in only: keep the first N lifts of each series (0: all; for quick grids).

    Returns
    -------
    Path
    """
    if str(data) != "standin":
        root = Path(data).expanduser()
        if not root.is_dir():
            raise FileNotFoundError(f"data: dataset folder {root} does not exist (give a WAY-EEG-GAL folder "
                                    "holding P1/ .. or 'standin')")
        return root
    from bci_data.standin import generate_dataset, generator_stamp

    parts = sorted({int(p) for p in participants})
    sers = sorted({int(s) for s in standin_series})
    want = {"generator": generator_stamp(), "participants": parts, "series": sers, "seed": int(standin_seed),
            "lifts": int(standin_lifts)}
    tag = hashlib.sha256(json.dumps(want, sort_keys=True).encode()).hexdigest()[:12]
    base = _cache_base(cache_dir) / "grid-standin"
    root = base / tag
    stamp = root / "GRID_STANDIN.json"
    with _file_lock(base / f"{tag}.lock"):
        if stamp.is_file():
            return root
        tmp = base / f"{tag}.tmp-{os.getpid()}"
        generate_dataset(tmp, parts, sers, seed=int(standin_seed), with_hs=False, progress=progress)
        if standin_lifts:
            _truncate_series(tmp, int(standin_lifts))
        (tmp / "GRID_STANDIN.json").write_text(json.dumps(want, indent=1))
        if root.exists():
            import shutil

            shutil.rmtree(root)
        os.replace(tmp, root)
    return root


def _truncate_series(root: Path, n_lifts: int) -> None:
    """Keep the first `n_lifts` lifts of every WS file under `root` (and drop the AllLifts tables,
    which would name the removed lifts)."""
    import scipy.io

    for ws_path in sorted(root.glob("P*/WS_P*_S*.mat")):
        ws = scipy.io.loadmat(ws_path)["ws"]
        ws["win"][0, 0] = ws["win"][0, 0][:, :n_lifts].copy()
        scipy.io.savemat(ws_path, {"ws": ws}, do_compression=False)
    for p in root.glob("P*/P*_AllLifts.mat"):
        p.unlink()


def participant_series(root, participant: int) -> list[int]:
    """The series present for `participant` in the dataset folder `root`."""
    from bci_data.dataset import WayEegGal

    return [int(s) for s in WayEegGal(Path(root)).series(int(participant))]


def _participant_files(root: Path, participant: int) -> list[Path]:
    folder = Path(root) / f"P{int(participant)}"
    files = sorted(folder.glob(f"WS_P{int(participant)}_S*.mat")) + sorted(folder.glob(f"P{int(participant)}_AllLifts.mat"))
    if not files:
        raise FileNotFoundError(f"participant {participant}: no WS_P{participant}_S*.mat in {folder}")
    return files


def data_fingerprint(root, participant: int, *, cache_dir=None) -> str:
    """A digest of the files of `participant` that the cells read (names, sizes and contents).

    File digests are remembered (by path, size and modification time) in ``$BCI_CACHE_DIR/grid-digests.json``,
    so a large dataset is read once.
    """
    files = _participant_files(Path(root), participant)
    memo_path = _cache_base(cache_dir) / "grid-digests.json"
    try:
        memo = json.loads(memo_path.read_text())
    except (OSError, ValueError):
        memo = {}
    h = hashlib.sha256()
    changed = False
    for f in files:
        st = f.stat()
        mkey = f"{f.resolve()}|{st.st_size}|{st.st_mtime_ns}"
        digest = memo.get(mkey)
        if digest is None:
            b = hashlib.blake2b(digest_size=16)
            with open(f, "rb") as fh:
                for chunk in iter(lambda: fh.read(1 << 22), b""):
                    b.update(chunk)
            digest = memo[mkey] = b.hexdigest()
            changed = True
        h.update(f"{f.name}|{st.st_size}|{digest}\n".encode())
    if changed:
        with _file_lock(memo_path.with_suffix(".lock")):
            try:
                memo = {**json.loads(memo_path.read_text()), **memo}
            except (OSError, ValueError):
                pass
            _atomic_write_bytes(memo_path, json.dumps(memo, indent=0).encode())
    return h.hexdigest()[:16]


def _filters_stamp() -> dict:
    """The filter settings and a digest of the code that applies them."""
    import bci_data.preprocessing as pre

    import bci_data.series as data_mod

    code = hashlib.sha256(Path(pre.__file__).read_bytes() + Path(data_mod.__file__).read_bytes()).hexdigest()[:12]
    return {"settings": pre.FilterSettings().to_dict(), "code": code}


def prepare_participant(root, participant: int, *, with_emg: bool, fingerprint: str | None = None,
                        cache_dir=None) -> list:
    """A participant's preprocessed lifts (every series), computed once and cached on disk.

    The cache (``$BCI_CACHE_DIR/grid-series/``) is keyed by participant, filter settings (and the
    code applying them), whether EMG was preprocessed, and the data fingerprint; a change of any of
    them preprocesses again.

    Returns
    -------
    list of bci_data.series.LiftRecord
    """
    from bci_data.series import load_lifts

    fp = fingerprint or data_fingerprint(root, participant, cache_dir=cache_dir)
    key = {"participant": int(participant), "with_emg": bool(with_emg), "data": fp, "filters": _filters_stamp()}
    tag = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
    path = _cache_base(cache_dir) / "grid-series" / f"P{int(participant)}-{tag}.pkl"
    try:
        with open(path, "rb") as fh:
            return pickle.load(fh)
    except (OSError, EOFError, pickle.UnpicklingError):
        pass
    records = load_lifts(root, [int(participant)], use_emg=bool(with_emg), progress=False)
    _atomic_write_bytes(path, pickle.dumps(records, protocol=pickle.HIGHEST_PROTOCOL))
    return records


# --------------------------------------------------------------------------------------------- cells

def cell_participants(cell: Mapping) -> list[int]:
    """The participants whose lifts a cell reads (trained on, then tested on)."""
    if cell["scope"] == "cross":
        return [int(p) for p in cell["train_participants"]] + [int(cell["participant"])]
    return [int(cell["participant"])]


def check_cell(cell: Mapping) -> None:
    """Raise ValueError naming the field when a cell's value is outside what is allowed."""
    unknown = sorted(set(cell) - set(CELL_FIELDS))
    if unknown:
        raise ValueError(f"cell has unknown field(s) {unknown}; allowed: {', '.join(CELL_FIELDS)}")
    for name, allowed in (("scope", SCOPES), ("protocol", PROTOCOLS), ("model", MODELS),
                          ("modality", MODALITIES), ("ablation", tuple(ABLATIONS))):
        if cell[name] not in allowed:
            raise ValueError(f"{name}: {cell[name]!r} is not allowed; expected one of {', '.join(allowed)}")
    for name in ("window", "step", "epochs", "patience", "batch_size", "evals_per_epoch", "n_boot"):
        v = cell[name]
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{name}: expected an integer >= 1, got {v!r}")
    for name in ("n_val", "n_test", "split_seed", "seed", "test_series", "participant"):
        v = cell[name]
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ValueError(f"{name}: expected an integer >= 0, got {v!r}")
    if not isinstance(cell["model_options"], Mapping):
        raise ValueError(f"model_options: expected a mapping, got {cell['model_options']!r}")
    if cell["scope"] == "cross":
        tp = cell["train_participants"]
        if not tp or int(cell["participant"]) in {int(p) for p in tp}:
            raise ValueError(f"cross cell: train_participants {tp} must be non-empty and exclude the tested "
                             f"participant {cell['participant']}")
    if cell["protocol"] == "loso" and cell["scope"] != "within":
        raise ValueError("protocol loso applies to within-participant cells only")
    if cell["protocol"] == "loso" and cell["test_series"] < 1:
        raise ValueError("protocol loso needs test_series >= 1 (the series held out)")


def _view(records: Sequence, modality: str) -> list:
    """The lifts as the model sees them: EEG, EMG alone (in the EEG slot), or both."""
    if modality == "emg":
        out = []
        for r in records:
            if r.emg is None:
                raise ValueError(f"modality emg: lift P{r.participant}-S{r.series}-L{r.lift} was prepared without EMG")
            out.append(replace(r, eeg=r.emg, eeg_names=r.emg_names, emg=None))
        return out
    return list(records)


def _loso_split(records: Sequence, *, test_series: int, n_val: int, seed: int):
    from bci_data.split import Split

    test = sorted(r.key for r in records if r.series == test_series)
    if not test:
        raise ValueError(f"leave-one-series-out: participant has no lifts in series {test_series} "
                         f"(series present: {sorted({r.series for r in records})})")
    rest = sorted(r.key for r in records if r.series != test_series)
    if len(rest) < n_val + 1:
        raise ValueError(f"leave-one-series-out: {len(rest)} lifts outside series {test_series}; n_val={n_val} "
                         "leaves none for training")
    p = records[0].participant
    order = np.random.default_rng([seed, p, test_series]).permutation(len(rest))
    sh = [rest[i] for i in order]
    return Split(sorted(sh[n_val:]), sorted(sh[:n_val]), test, int(seed), protocol="loso")


def _train_config(cell: Mapping, rate_hz: float):
    from .training import TrainConfig

    n = float(cell["delay_ms"]) * 1e-3 * rate_hz
    if cell["delay_ms"] < 0 or abs(n - round(n)) > 1e-6:
        raise ValueError(f"delay_ms: {cell['delay_ms']} is not a whole number (>= 0) of samples at {rate_hz} Hz")
    if cell["ablation"] != "full" and cell["model"] not in ("cnn_attention", "paper"):
        raise ValueError(f"ablation {cell['ablation']!r} removes a block of the CNN-attention network; model "
                         f"{cell['model']!r} has none (use ablation 'full')")
    overrides = {**ABLATIONS[cell["ablation"]], **dict(cell["model_options"])}
    return TrainConfig(model=cell["model"], model_overrides=overrides, use_emg=cell["modality"] == "eeg+emg",
                       window=int(cell["window"]), delay_samples=int(round(n)), step=int(cell["step"]),
                       n_val=int(cell["n_val"]), n_test=0, split_seed=int(cell["split_seed"]),
                       seed=int(cell["seed"]), max_epochs=int(cell["epochs"]), patience=int(cell["patience"]),
                       batch_size=int(cell["batch_size"]), lr=float(cell["lr"]),
                       weight_decay=float(cell["weight_decay"]), max_time_s=cell["max_time_s"],
                       evals_per_epoch=int(cell["evals_per_epoch"]))


def run_cell(cell: Mapping, records: Mapping[int, Sequence], *, progress: bool = False) -> dict:
    """Train the cell's configuration and score it once on its test lifts.

    Parameters
    ----------
    cell : mapping
        Every field of :data:`CELL_FIELDS`.
    records : mapping participant -> preprocessed lifts (:func:`prepare_participant`)
        At least the participants of :func:`cell_participants`.
    progress : bool
        Show the training bar.

    Returns
    -------
    dict
        ``pcc_x, pcc_y, pcc_z, pcc_mean_axis`` (midpoint, per axis and their mean), ``rmse_cm``
        (midpoint, over the three axes), each with ``<name>_lo`` / ``<name>_hi`` (95 % percentile
        bootstrap interval over the test lifts) and ``floor_<name>`` (the training-mean predictor on
        the same windows; its PCC is 0 by definition, its RMSE has an interval too); ``pcc_overall``
        (the paper's concatenated figure) and its floor; ``rmse_gain_cm`` (floor RMSE minus the
        model's, with a paired interval); counts of lifts and windows, ``n_params``, ``epochs_run``,
        ``best_epoch``, ``val_pcc_mean_axis``, ``train_s``.

    Raises
    ------
    ValueError
        An impossible configuration (window too short for the architecture, too few lifts, ...).
    """
    from bci_data.split import split_lifts
    from .metrics import mean_predictor_metrics, regression_metrics
    from .timing_baselines import TimingBaselines
    from .training import evaluate_records, train_decoder

    check_cell(cell)
    missing = [p for p in cell_participants(cell) if p not in records]
    if missing:
        raise ValueError(f"no prepared lifts of participant(s) {missing}")
    modality = cell["modality"]
    test_recs = _view(records[int(cell["participant"])], modality)
    if cell["scope"] == "cross":
        train_recs = [r for p in cell["train_participants"] for r in _view(records[int(p)], modality)]
        split = split_lifts(train_recs, n_val=int(cell["n_val"]), n_test=0, seed=int(cell["split_seed"]))
    elif cell["protocol"] == "loso":
        split = _loso_split(test_recs, test_series=int(cell["test_series"]), n_val=int(cell["n_val"]),
                            seed=int(cell["split_seed"]))
        test_keys = set(split.test)
        train_recs = [r for r in test_recs if r.key not in test_keys]
        test_recs = [r for r in test_recs if r.key in test_keys]
        split = replace(split, test=[])
    else:
        split = split_lifts(test_recs, n_val=int(cell["n_val"]), n_test=int(cell["n_test"]),
                            seed=int(cell["split_seed"]))
        test_keys = set(split.test)
        train_recs = [r for r in test_recs if r.key not in test_keys]
        test_recs = [r for r in test_recs if r.key in test_keys]
        split = replace(split, test=[])
    if len(test_recs) < 1:
        raise ValueError("no test lifts (n_test = 0?)")
    cfg = _train_config(cell, train_recs[0].eeg_rate_hz)
    t0 = time.perf_counter()
    decoder, _ = train_decoder(train_recs, cfg, split=split, progress=progress,
                               data_description={"participants": cell_participants(cell)})
    train_s = time.perf_counter() - t0
    scores, pred_m, true_m, idx = evaluate_records(decoder, test_recs, return_predictions=True,
                                                   timing=TimingBaselines.fit(train_recs))
    norm = decoder.normalisation
    std = dict(target_std_m=norm.target_std_m, midpoint_std_m=norm.midpoint_std_m)
    m = regression_metrics(pred_m, true_m, **std)
    floor = mean_predictor_metrics(true_m, norm.target_mean_m, **std)
    boot = bootstrap_over_lifts(pred_m, true_m, idx.lift_of, norm.target_mean_m, n_boot=int(cell["n_boot"]),
                                seed=int(cell["split_seed"]))
    out: dict = {}
    for a in _AXES:
        out[f"pcc_{a}"] = m[f"pcc_{a}"]
        out[f"floor_pcc_{a}"] = floor[f"pcc_{a}"]
    out["pcc_mean_axis"] = m["pcc_mean_axis"]
    out["floor_pcc_mean_axis"] = floor["pcc_mean_axis"]
    out["rmse_cm"] = m["rmse_cm_overall"]
    out["floor_rmse_cm"] = floor["rmse_cm_overall"]
    out["rmse_gain_cm"] = floor["rmse_cm_overall"] - m["rmse_cm_overall"]
    out.update(boot)
    out["pcc_overall"] = m["pcc_overall"]
    out["floor_pcc_overall"] = floor["pcc_overall"]
    # the timing baselines on the same windows, and what the decoder carries beyond them
    out.update({k: v for k, v in scores["headline"].items() if k.startswith(_TIMING_KEYS) and not isinstance(v, list)})
    tr = decoder.meta["training"]
    out.update({
        "val_pcc_mean_axis": decoder.meta["metrics"]["val"]["pcc_mean_axis"],
        "n_test_lifts": len(test_recs), "n_test_windows": int(len(idx)),
        "n_train_lifts": len(split.train), "n_val_lifts": len(split.val),
        "n_train_windows": int(tr["n_train_windows"]),
        "n_params": int(sum(p.numel() for p in decoder.net.parameters() if p.requires_grad)),
        "epochs_run": int(tr.get("epochs_run", 0)), "best_epoch": int(tr.get("best_epoch", 0)),
        "train_s": train_s,
    })
    return out


def bootstrap_over_lifts(pred_m: np.ndarray, true_m: np.ndarray, lift_of: np.ndarray, train_mean_m,
                         *, n_boot: int = 1000, confidence: float = 0.95, seed: int = 0) -> dict:
    """Percentile bootstrap intervals of the midpoint figures, resampling whole test lifts.

    Each resample draws as many lifts as there are, with replacement, and scores the windows of the
    drawn lifts together (a lift drawn twice counts twice), as the point estimate scores all of them.

    Parameters
    ----------
    pred_m, true_m : (N, 6) index then thumb positions, m
    lift_of : (N,) lift of each window
    train_mean_m : (6,) training mean of the outputs, m (the floor's constant prediction)
    n_boot : int
    confidence : float
    seed : int

    Returns
    -------
    dict
        ``pcc_x_lo .. pcc_mean_axis_hi``, ``rmse_cm_lo/hi``, ``floor_rmse_cm_lo/hi``,
        ``rmse_gain_cm_lo/hi``; NaN when there are fewer than 2 test lifts.
    """
    mp, mt, mf = midpoint(pred_m), midpoint(true_m), midpoint(train_mean_m)
    lifts, inv = np.unique(np.asarray(lift_of), return_inverse=True)
    n_l = lifts.size
    names = [f"pcc_{a}" for a in _AXES] + ["pcc_mean_axis", "rmse_cm", "floor_rmse_cm", "rmse_gain_cm"]
    if n_l < 2:
        return {f"{n}_{s}": float("nan") for n in names for s in ("lo", "hi")}
    # per-lift sufficient statistics: (n_l, 3 axes) each
    def per_lift(v):
        return np.stack([np.bincount(inv, weights=v[:, j], minlength=n_l) for j in range(v.shape[1])], axis=1)

    cnt = np.bincount(inv, minlength=n_l).astype(np.float64)
    sp, st = per_lift(mp), per_lift(mt)
    spp, stt, spt = per_lift(mp * mp), per_lift(mt * mt), per_lift(mp * mt)
    se = per_lift((mp - mt) ** 2)
    sf = per_lift((mf[None, :] - mt) ** 2)
    rng = np.random.default_rng([int(seed), 7])
    w = rng.multinomial(n_l, np.full(n_l, 1.0 / n_l), size=int(n_boot)).astype(np.float64)  # (B, n_l)
    n = (w @ cnt)[:, None]
    Sp, St, Spp, Stt, Spt = w @ sp, w @ st, w @ spp, w @ stt, w @ spt
    cov = n * Spt - Sp * St
    var = (n * Spp - Sp ** 2) * (n * Stt - St ** 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.where(var > 0, cov / np.sqrt(np.where(var > 0, var, 1.0)), 0.0)
    rm = np.sqrt((w @ se).sum(axis=1) / (3 * n[:, 0])) * 100.0
    rf = np.sqrt((w @ sf).sum(axis=1) / (3 * n[:, 0])) * 100.0
    samples = {"pcc_x": r[:, 0], "pcc_y": r[:, 1], "pcc_z": r[:, 2], "pcc_mean_axis": r.mean(axis=1),
               "rmse_cm": rm, "floor_rmse_cm": rf, "rmse_gain_cm": rf - rm}
    q = (1.0 - confidence) / 2.0
    out = {}
    for k in names:
        lo, hi = np.quantile(samples[k], [q, 1.0 - q])
        out[f"{k}_lo"], out[f"{k}_hi"] = float(lo), float(hi)
    return out
