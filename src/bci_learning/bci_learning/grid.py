"""The paper's experiments as one resumable grid of cells, scheduled on Ray.

Usage::

    python -m bci_learning.grid run --grid paper --out runs/paper            # local Ray instance
    python -m bci_learning.grid run --grid small --out runs/small --serial   # in this process, one cell at a time
    python -m bci_learning.grid run --grid my.yaml --out DIR --address auto  # a running Ray cluster
    python -m bci_learning.grid list --grid paper                            # the cells, without running them
    python -m bci_learning.grid table --grid paper --out runs/paper          # rebuild the tables from DIR

A grid (``config/grids/<name>.yaml`` or any YAML file) names the dataset, the participants (within:
trained and tested on each; cross: trained on some, tested on others), the split seeds, the protocols
(``lifts``: a seeded shuffle of the lifts; ``loso``: leave one series out, one cell per series), the
defaults of every cell, and experiments: each a product of axes (model, modality, window, delay_ms,
ablation, scope, ... any cell field), expanded over participants, protocols and split seeds. The grid
is the union of its experiments; a cell named by two experiments is computed once.

Each cell is a Ray task (``--threads`` CPUs and torch threads each; a local instance uses every
core unless ``--num-cpus``; ``--address`` joins a running cluster, whose nodes need the project
installed and the dataset at the same path). Each participant's preprocessed lifts are computed
once (a Ray task, cached on disk by participant, filters and data fingerprint) and shared with its
cells through Ray's object store. Results live in ``OUT/cells/<key>.json``, the key a hash of the
cell's configuration and the fingerprints of the data it reads: a finished cell is never rerun, a
cell that fails is recorded with its error (``--retry-failed`` runs those again) and the grid goes
on; Ctrl-C stops the grid, keeps every finished cell and the same command continues. The tables
(``results.csv``, ``results.parquet`` when pyarrow is installed, ``results.md``) and plots
(``plot_<experiment>.png``) hold every cell: its figures beside the training-mean floor with 95 %
bootstrap intervals over the test lifts, its configuration, seeds and wall time.

What a cell computes (data, training, evaluation) is :mod:`bci_learning.grid_cell`'s alone.
"""
from __future__ import annotations

import argparse
import csv
import hashlib
import itertools
import json
import math
import os
import socket
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping, Sequence

from bci_data.files import json_safe

from . import grid_cell

__all__ = ["load_grid", "expand_grid", "cell_key", "cell_label", "ResultStore", "run_grid", "write_tables",
           "main"]

_GRID_KEYS = ("name", "description", "data", "standin", "participants", "cross", "split_seeds", "protocols",
              "defaults", "experiments")
_BLOCK_SELECTORS = ("participants", "protocols", "split_seeds")
#: Label fields of a cell, in table order.
LABEL_FIELDS = ("scope", "participant", "train_participants", "protocol", "test_series", "model", "modality",
                "window", "delay_ms", "ablation", "split_seed", "seed")
_TRAIN_FIELDS = ("epochs", "patience", "batch_size", "lr", "weight_decay", "step", "n_val", "n_test",
                 "max_time_s", "evals_per_epoch", "n_boot", "model_options")


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ------------------------------------------------------------------------------------------- grid files

def _grid_dirs() -> list[Path]:
    dirs = []
    if os.environ.get("BCI_ROOT"):
        dirs.append(Path(os.environ["BCI_ROOT"]) / "config" / "grids")
    dirs.append(Path.cwd() / "config" / "grids")
    here = Path(__file__).resolve()
    for up in here.parents:
        if (up / "config" / "grids").is_dir():
            dirs.append(up / "config" / "grids")
            break
    return dirs


def resolve_grid_path(spec: str) -> Path:
    """A grid name (``paper``, ``small``: ``config/grids/<name>.yaml``) or a YAML file's path."""
    p = Path(spec).expanduser()
    if p.suffix in (".yaml", ".yml") or p.is_file():
        if not p.is_file():
            raise FileNotFoundError(f"--grid: grid file {p} does not exist")
        return p
    tried = []
    for d in _grid_dirs():
        f = d / f"{spec}.yaml"
        tried.append(str(f))
        if f.is_file():
            return f
    names = sorted({f.stem for d in _grid_dirs() if d.is_dir() for f in d.glob("*.yaml")})
    raise FileNotFoundError(f"--grid: no grid named {spec!r} (looked for {', '.join(tried)}); named grids: "
                            f"{', '.join(names) or 'none'}; or give a YAML file's path")


def _int_list(where: str, v) -> list[int]:
    if isinstance(v, (int, str)) and not isinstance(v, bool):
        v = [v]
    try:
        out = [int(x) for x in v]
    except (TypeError, ValueError):
        raise ValueError(f"{where}: expected a list of integers, got {v!r}") from None
    if not out:
        raise ValueError(f"{where}: expected at least one integer")
    return out


def load_grid(spec, overrides: Sequence[str] = ()) -> dict:
    """Read and check a grid file (name or path, or an already loaded dict); `overrides` are
    ``key=value`` strings setting a default of every cell (``epochs=2``), a top-level key
    (``participants=[3,4]``), an axis of one experiment (``experiments.models.scope=within``) or a
    stand-in setting (``standin.series=[1]``), the value read as YAML."""
    import yaml

    if isinstance(spec, Mapping):
        g, source = dict(spec), "<dict>"
    else:
        path = resolve_grid_path(str(spec))
        with open(path) as fh:
            g = yaml.safe_load(fh) or {}
        source = str(path)
        if not isinstance(g, dict):
            raise ValueError(f"{path}: a grid file holds a mapping, got {type(g).__name__}")
        g.setdefault("name", path.stem)
    g["defaults"] = dict(g.get("defaults") or {})
    for o in overrides:
        if "=" not in o:
            raise ValueError(f"--set {o!r}: expected key=value")
        k, v = o.split("=", 1)
        k = k.strip()
        v = yaml.safe_load(v)
        if k.startswith("defaults."):
            k = k[len("defaults."):]
        if k.startswith("experiments.") and k.count(".") == 2:  # experiments.NAME.AXIS
            _, name, axis = k.split(".")
            exps = g.setdefault("experiments", {}) or {}
            if name not in exps:
                raise ValueError(f"--set {k}: the grid has no experiment {name!r}; it has {', '.join(exps)}")
            exps[name] = {**(exps[name] or {}), axis: v}
        elif k.startswith("standin.") and k.count(".") == 1:
            g["standin"] = {**(g.get("standin") or {}), k.split(".")[1]: v}
        elif k in _GRID_KEYS:
            g[k] = v
        elif k in grid_cell.CELL_FIELDS:
            g["defaults"][k] = v
        else:
            raise ValueError(f"--set {k}: not a grid key ({', '.join(_GRID_KEYS)}) nor a cell field "
                             f"({', '.join(grid_cell.CELL_FIELDS)})")
    unknown = sorted(set(g) - set(_GRID_KEYS))
    if unknown:
        raise ValueError(f"{source}: unknown key(s) {unknown}; allowed: {', '.join(_GRID_KEYS)}")
    bad = sorted(set(g["defaults"]) - set(grid_cell.CELL_FIELDS))
    if bad:
        raise ValueError(f"{source}: defaults has unknown cell field(s) {bad}; allowed: "
                         f"{', '.join(grid_cell.CELL_FIELDS)}")
    g.setdefault("data", "standin")
    g["standin"] = dict(g.get("standin") or {})
    g["participants"] = _int_list("participants", g.get("participants", [1]))
    g["split_seeds"] = _int_list("split_seeds", g.get("split_seeds", [0]))
    protocols = g.get("protocols", ["lifts"])
    g["protocols"] = [protocols] if isinstance(protocols, str) else list(protocols)
    for pr in g["protocols"]:
        if pr not in grid_cell.PROTOCOLS:
            raise ValueError(f"protocols: {pr!r} is not allowed; expected {', '.join(grid_cell.PROTOCOLS)}")
    cross = g.get("cross")
    if cross:
        if not isinstance(cross, Mapping) or set(cross) - {"train", "test"} or "train" not in cross or "test" not in cross:
            raise ValueError(f"cross: expected {{train: [participants], test: [participants]}}, got {cross!r}")
        g["cross"] = {"train": _int_list("cross.train", cross["train"]), "test": _int_list("cross.test", cross["test"])}
        overlap = set(g["cross"]["train"]) & set(g["cross"]["test"])
        if overlap:
            raise ValueError(f"cross: participants {sorted(overlap)} are both trained and tested on")
    else:
        g["cross"] = None
    exps = g.get("experiments") or {"default": {}}
    if not isinstance(exps, Mapping):
        raise ValueError(f"experiments: expected a mapping name -> axes, got {type(exps).__name__}")
    g["experiments"] = {}
    for name, axes in exps.items():
        axes = dict(axes or {})
        bad = sorted(set(axes) - set(grid_cell.CELL_FIELDS) - set(_BLOCK_SELECTORS))
        if bad:
            raise ValueError(f"experiments.{name}: unknown axis/axes {bad}; allowed: cell fields "
                             f"({', '.join(grid_cell.CELL_FIELDS)}) and {', '.join(_BLOCK_SELECTORS)}")
        g["experiments"][str(name)] = axes
    return g


def grid_participants(g: Mapping) -> list[int]:
    """Every participant the grid reads."""
    ps = set(g["participants"])
    for axes in g["experiments"].values():
        if "participants" in axes:
            ps |= set(_int_list("participants", axes["participants"]))
    if g["cross"]:
        ps |= set(g["cross"]["train"]) | set(g["cross"]["test"])
    return sorted(ps)


def _canonical(cell: dict) -> dict:
    """Cell values in one canonical form (so equal configurations hash equally)."""
    c = dict(cell)
    for k in ("delay_ms", "lr", "weight_decay"):
        if isinstance(c[k], (int, float)) and not isinstance(c[k], bool):
            c[k] = float(c[k])
    if c["max_time_s"] is not None:
        c["max_time_s"] = float(c["max_time_s"])
    c["train_participants"] = sorted(int(p) for p in (c["train_participants"] or []))
    c["model_options"] = json.loads(json.dumps(dict(c["model_options"] or {}), sort_keys=True))
    if c["scope"] == "within":
        c["train_participants"] = []
    if c["protocol"] != "loso":
        c["test_series"] = 0
    if c["scope"] == "cross" or c["protocol"] == "loso":
        c["n_test"] = 0  # the test lifts are all of the participant's, or the held-out series
    return c


def expand_grid(g: Mapping, series_of: Callable[[int], Sequence[int]]) -> list[tuple[dict, list[str]]]:
    """The grid's cells, in a fixed order, each once, with the experiments that name it.

    Parameters
    ----------
    g : a grid from :func:`load_grid`
    series_of : participant -> the series it has (for leave-one-series-out cells)

    Returns
    -------
    list of (cell, experiment names)
    """
    cells: dict[str, tuple[dict, list[str]]] = {}
    base = {**grid_cell.CELL_FIELDS, **g["defaults"]}
    for name, axes in g["experiments"].items():
        axes = dict(axes)
        participants = _int_list(f"experiments.{name}.participants", axes.pop("participants", g["participants"]))
        protocols = axes.pop("protocols", g["protocols"])
        protocols = [protocols] if isinstance(protocols, str) else list(protocols)
        seeds = _int_list(f"experiments.{name}.split_seeds", axes.pop("split_seeds", g["split_seeds"]))
        scopes = axes.pop("scope", base["scope"])
        scopes = [scopes] if isinstance(scopes, str) else list(scopes)
        for s in scopes:
            if s not in grid_cell.SCOPES:
                raise ValueError(f"experiments.{name}.scope: {s!r} is not allowed; expected "
                                 f"{', '.join(grid_cell.SCOPES)}")
        fixed_list = {"train_participants", "model_options"}
        names = list(axes)
        values = [v if isinstance(v, list) and not (k in fixed_list and v and not isinstance(v[0], (list, dict)))
                  else [v] for k, v in axes.items()]
        for combo in itertools.product(*values):
            over = dict(zip(names, combo))
            for scope in scopes:
                for seed in seeds:
                    if scope == "cross":
                        if not g["cross"]:
                            raise ValueError(f"experiments.{name}: scope cross needs the grid's cross: "
                                             "{train: [...], test: [...]}")
                        for q in g["cross"]["test"]:
                            _add(cells, {**base, **over, "scope": "cross", "participant": q,
                                         "train_participants": g["cross"]["train"], "protocol": "lifts",
                                         "split_seed": seed}, name)
                        continue
                    for p in participants:
                        for pr in protocols:
                            c = {**base, **over, "scope": "within", "participant": p, "protocol": pr,
                                 "split_seed": seed}
                            if pr == "loso":
                                for s in series_of(p):
                                    _add(cells, {**c, "test_series": int(s)}, name)
                            else:
                                _add(cells, c, name)
    return list(cells.values())


def _add(cells: dict, cell: dict, experiment: str) -> None:
    c = _canonical(cell)
    grid_cell.check_cell(c)
    k = json.dumps(c, sort_keys=True)
    if k in cells:
        if experiment not in cells[k][1]:
            cells[k][1].append(experiment)
    else:
        cells[k] = (c, [experiment])


def cell_key(cell: Mapping, fingerprints: Mapping[int, str]) -> str:
    """The key of a cell's result: a hash of its configuration, the fingerprints of the data it reads
    and the adapter's version."""
    payload = {"cell": cell, "adapter": grid_cell.ADAPTER_VERSION,
               "data": {str(p): fingerprints[p] for p in grid_cell.cell_participants(cell)}}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:20]


def cell_label(cell: Mapping) -> str:
    """A short readable name: ``P3 lifts s0 cnn_attention eeg w250 d200 full``."""
    if cell["scope"] == "cross":
        who = f"{'+'.join(map(str, cell['train_participants']))}->P{cell['participant']}"
    else:
        who = f"P{cell['participant']}"
    prot = f"loso-S{cell['test_series']}" if cell["protocol"] == "loso" else cell["protocol"]
    if cell["scope"] == "cross":
        prot = "cross"
    d = cell["delay_ms"]
    return (f"{who} {prot} s{cell['split_seed']} {cell['model']} {cell['modality']} w{cell['window']} "
            f"d{int(d) if float(d).is_integer() else d} {cell['ablation']}")


# ---------------------------------------------------------------------------------------------- results

class ResultStore:
    """One JSON file per finished cell under ``out_dir/cells``, written atomically."""

    def __init__(self, out_dir):
        self.dir = Path(out_dir) / "cells"
        self.dir.mkdir(parents=True, exist_ok=True)

    def path(self, key: str) -> Path:
        return self.dir / f"{key}.json"

    def get(self, key: str) -> dict | None:
        try:
            return json.loads(self.path(key).read_text())
        except (OSError, ValueError):
            return None

    def put(self, key: str, record: dict) -> None:
        p = self.path(key)
        tmp = p.with_name(f".{p.name}.tmp-{os.getpid()}")
        tmp.write_text(json.dumps(json_safe(record), indent=1))
        os.replace(tmp, p)


# ---------------------------------------------------------------------------------------------- running

def _set_threads(threads: int) -> None:
    import torch

    torch.set_num_threads(max(1, int(threads)))


def _execute_cell(cell: dict, records: Mapping[int, Sequence], threads: int) -> dict:
    """Run one cell, catching its failure; the record stored for it (less the key and experiments)."""
    _set_threads(threads)
    t0 = time.perf_counter()
    started = time.time()
    rec = {"cell": cell, "host": socket.gethostname(), "pid": os.getpid(), "threads": int(threads),
           "started_unix": started, "adapter_version": grid_cell.ADAPTER_VERSION}
    try:
        rec["metrics"] = grid_cell.run_cell(cell, records)
        rec["status"] = "ok"
    except KeyboardInterrupt:
        raise
    except Exception as e:  # noqa: BLE001 - a failing cell is recorded and the grid goes on
        rec["status"] = "failed"
        rec["error"] = f"{type(e).__name__}: {e}"
        rec["traceback"] = traceback.format_exc(limit=8)
    rec["wall_s"] = time.perf_counter() - t0
    return rec


def _prepare_task(root: str, participant: int, with_emg: bool, fingerprint: str, cache_dir):
    return grid_cell.prepare_participant(root, participant, with_emg=with_emg, fingerprint=fingerprint,
                                         cache_dir=cache_dir)


def _cell_task(cell: dict, threads: int, *participant_records):
    records = dict(zip(grid_cell.cell_participants(cell), participant_records))
    return _execute_cell(cell, records, threads)


@dataclass
class GridRun:
    """What :func:`run_grid` did."""

    n_cells: int
    n_skipped: int                   # finished before this run
    n_ok: int = 0                    # finished in this run
    n_failed: int = 0                # failed in this run
    interrupted: bool = False
    wall_s: float = 0.0
    mode: str = "ray"
    tables: dict = field(default_factory=dict)

    @property
    def n_run(self) -> int:
        return self.n_ok + self.n_failed


class _Progress:
    """One bar for the grid (done, running, failed, ETA) and a line per finished cell."""

    def __init__(self, total: int, initial: int, name: str, enabled: bool):
        from tqdm.auto import tqdm

        self.bar = tqdm(total=total, initial=initial, desc=f"grid {name}", unit="cell", dynamic_ncols=True,
                        file=sys.stderr, disable=not enabled, mininterval=0.5)
        self.enabled = enabled
        self.failed = 0
        self.running = 0
        self._post()

    def _post(self):
        self.bar.set_postfix_str(f"running {self.running}, failed {self.failed}")

    def set_running(self, n: int) -> None:
        if n != self.running:
            self.running = n
            self._post()

    def finished(self, key: str, rec: dict) -> None:
        line = _cell_line(rec)
        if self.enabled:
            self.bar.write(line, file=sys.stderr)
        else:
            _log(line)
        if rec["status"] != "ok":
            self.failed += 1
        self._post()
        self.bar.update(1)

    def close(self):
        self.bar.close()


def _f(v, spec=".3f") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def _cell_line(rec: dict) -> str:
    lab = cell_label(rec["cell"])
    if rec["status"] != "ok":
        err = rec.get("error", "").splitlines()[0][:200] if rec.get("error") else "?"
        return f"FAIL {lab} | {err} | {rec.get('wall_s', 0):.1f} s"
    m = rec["metrics"]
    return (f"ok   {lab} | PCC x/y/z {_f(m.get('pcc_x'), '.2f')}/{_f(m.get('pcc_y'), '.2f')}/{_f(m.get('pcc_z'), '.2f')}"
            f" mean {_f(m.get('pcc_mean_axis'))} [{_f(m.get('pcc_mean_axis_lo'))}, {_f(m.get('pcc_mean_axis_hi'))}]"
            f" (floor {_f(m.get('floor_pcc_mean_axis'), '.2f')}) | RMSE {_f(m.get('rmse_cm'), '.2f')} cm "
            f"[{_f(m.get('rmse_cm_lo'), '.2f')}, {_f(m.get('rmse_cm_hi'), '.2f')}] (floor {_f(m.get('floor_rmse_cm'), '.2f')})"
            f" | {rec.get('wall_s', 0):.1f} s")


def run_grid(grid, out_dir, *, data: str | None = None, address: str | None = None, serial: bool = False,
             num_cpus: int | None = None, threads: int = 0, retry_failed: bool = False, only: Sequence[str] = (),
             progress: bool = True, cache_dir=None, overrides: Sequence[str] = ()) -> GridRun:
    """Run every cell of `grid` not yet finished in `out_dir`, then write the tables.

    Parameters
    ----------
    grid : name, YAML path or dict (see :func:`load_grid`)
    out_dir : path
        Results folder (``cells/`` and the tables); the same folder resumes.
    data : str, optional
        Dataset folder or ``'standin'``; default: the grid's ``data``.
    address : str, optional
        A running Ray cluster (``auto``, ``ray://host:10001``, ``host:6379``); default: a local
        instance (or the one this process has already started).
    serial : bool
        Run the cells in this process, one at a time, without Ray.
    num_cpus : int, optional
        CPUs of the local instance (default: every core).
    threads : int
        CPUs and torch threads per cell (0: 1 on Ray, every core in serial).
    retry_failed : bool
        Run again the cells recorded as failed.
    only : experiment names to run (default: all)
    progress : bool
    cache_dir : path, optional
        Caches (stand-in, preprocessed lifts, digests); default ``$BCI_CACHE_DIR``.

    Returns
    -------
    GridRun
    """
    t_start = time.perf_counter()
    g = load_grid(grid, overrides)
    if only:
        missing = sorted(set(only) - set(g["experiments"]))
        if missing:
            raise ValueError(f"--only: no experiment(s) {missing} in grid {g['name']}; it has "
                             f"{', '.join(g['experiments'])}")
        g["experiments"] = {k: v for k, v in g["experiments"].items() if k in only}
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    participants = grid_participants(g)
    st = g["standin"]
    root = grid_cell.dataset_root(data or g["data"], participants, standin_series=st.get("series", [1, 2, 3]),
                                  standin_seed=int(st.get("seed", 0)), standin_lifts=int(st.get("lifts", 0)),
                                  cache_dir=cache_dir, progress=progress)
    fingerprints = {p: grid_cell.data_fingerprint(root, p, cache_dir=cache_dir) for p in participants}
    cells = expand_grid(g, lambda p: grid_cell.participant_series(root, p))
    keys = [cell_key(c, fingerprints) for c, _ in cells]
    store = ResultStore(out_dir)
    (out_dir / "grid.json").write_text(json.dumps(json_safe({"grid": g, "data": str(root),
                                                              "fingerprints": fingerprints}), indent=1))

    def finished(k):
        r = store.get(k)
        return r is not None and (r.get("status") == "ok" or (r.get("status") == "failed" and not retry_failed))

    todo = [(k, c, e) for k, (c, e) in zip(keys, cells) if not finished(k)]
    run = GridRun(n_cells=len(cells), n_skipped=len(cells) - len(todo), mode="serial" if serial else "ray")
    _log(f"grid {g['name']}: {len(cells)} cells, {run.n_skipped} already finished in {out_dir}, "
         f"{len(todo)} to run ({'serially in this process' if serial else 'on Ray'}); data {root}")
    bar = _Progress(len(cells), run.n_skipped, g["name"], progress)
    with_emg = {p: False for p in participants}
    for _, c, _ in todo:
        if c["modality"] != "eeg":
            for p in grid_cell.cell_participants(c):
                with_emg[p] = True

    def record(k, c, e, rec):
        rec.update({"key": k, "data": {str(p): fingerprints[p] for p in grid_cell.cell_participants(c)}})
        store.put(k, rec)
        if rec["status"] == "ok":
            run.n_ok += 1
        else:
            run.n_failed += 1
        bar.finished(k, rec)

    try:
        if not todo:
            pass
        elif serial:
            _run_serial(todo, root, with_emg, fingerprints, cache_dir, threads or (os.cpu_count() or 1), record, bar)
        else:
            _run_ray(todo, root, with_emg, fingerprints, cache_dir, threads or 1, address, num_cpus, record, bar)
    except KeyboardInterrupt:
        run.interrupted = True
    finally:
        bar.close()
    run.wall_s = time.perf_counter() - t_start
    run.tables = write_tables(g, cells, keys, store, out_dir)
    left = run.n_cells - run.n_skipped - run.n_run
    _log(f"grid {g['name']}: {run.n_ok} cells finished, {run.n_failed} failed, {run.n_skipped} skipped "
         f"(finished before), {left} left, in {run.wall_s:.1f} s"
         + ("; interrupted: the same command continues" if run.interrupted else ""))
    _log("tables: " + ", ".join(str(p) for p in run.tables.values()))
    return run


def _run_serial(todo, root, with_emg, fingerprints, cache_dir, threads, record, bar) -> None:
    prepared: dict[int, list] = {}
    for k, c, e in todo:
        try:
            for p in grid_cell.cell_participants(c):
                if p not in prepared:
                    prepared[p] = grid_cell.prepare_participant(root, p, with_emg=with_emg[p],
                                                                fingerprint=fingerprints[p], cache_dir=cache_dir)
        except Exception as err:  # noqa: BLE001 - unreadable data fails its cells, the grid goes on
            rec = {"cell": c, "status": "failed", "error": f"preparing the data: {type(err).__name__}: {err}",
                   "traceback": traceback.format_exc(limit=8), "wall_s": 0.0}
            record(k, c, e, rec)
            continue
        bar.set_running(1)
        rec = _execute_cell(c, {p: prepared[p] for p in grid_cell.cell_participants(c)}, threads)
        bar.set_running(0)
        record(k, c, e, rec)


def _run_ray(todo, root, with_emg, fingerprints, cache_dir, threads, address, num_cpus, record, bar) -> None:
    import ray

    started_here = False
    if not ray.is_initialized():
        kw = dict(include_dashboard=False, log_to_driver=False, configure_logging=True, logging_level="warning")
        if address:
            ray.init(address=address, **kw)
        else:  # a new local instance, whatever RAY_ADDRESS says
            ray.init(address="local", num_cpus=num_cpus or os.cpu_count() or 1, **kw)
        started_here = True
    try:
        total_cpus = int(ray.cluster_resources().get("CPU", 1))
        if threads > total_cpus:
            raise ValueError(f"--threads {threads}: the Ray instance has only {total_cpus} CPUs")
        capacity = max(1, total_cpus // threads)
        prep = ray.remote(_prepare_task).options(num_cpus=1, max_retries=1)
        task = ray.remote(_cell_task).options(num_cpus=threads, max_retries=1)
        needed = sorted({p for _, c, _ in todo for p in grid_cell.cell_participants(c)})
        prep_refs = {p: prep.remote(str(root), p, with_emg[p], fingerprints[p], cache_dir) for p in needed}
        pending = {}
        for k, c, e in todo:
            ref = task.remote(c, threads, *[prep_refs[p] for p in grid_cell.cell_participants(c)])
            pending[ref] = (k, c, e)
        bar.set_running(min(len(pending), capacity))
        try:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
                for ref in done:
                    k, c, e = pending.pop(ref)
                    try:
                        rec = ray.get(ref)
                    except (ray.exceptions.TaskCancelledError, KeyboardInterrupt):
                        raise KeyboardInterrupt from None  # stopped, not failed: the cell stays to run
                    except Exception as err:  # noqa: BLE001 - a lost worker or unreadable data fails the cell
                        if isinstance(getattr(err, "cause", None), KeyboardInterrupt):
                            raise KeyboardInterrupt from None
                        rec = {"cell": c, "status": "failed", "error": f"{type(err).__name__}: {err}",
                               "wall_s": 0.0}
                    record(k, c, e, rec)
                bar.set_running(min(len(pending), capacity))
        except KeyboardInterrupt:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
    finally:
        if started_here:
            ray.shutdown()


# ----------------------------------------------------------------------------------------------- tables

def _rows(cells, keys, store: ResultStore) -> list[dict]:
    rows = []
    for (c, exps), k in zip(cells, keys):
        rec = store.get(k) or {}
        row = {"key": k, "status": rec.get("status", "pending"), "experiments": ";".join(exps),
               "label": cell_label(c)}
        for f in LABEL_FIELDS:
            v = c[f]
            row[f] = "+".join(map(str, v)) if f == "train_participants" else v
        row.update(rec.get("metrics") or {})
        row["wall_s"] = rec.get("wall_s")
        row["threads"] = rec.get("threads")
        row["host"] = rec.get("host")
        for f in _TRAIN_FIELDS:
            row[f] = json.dumps(c[f], sort_keys=True) if f == "model_options" else c[f]
        row["data"] = ";".join(f"P{p}:{fp}" for p, fp in (rec.get("data") or {}).items())
        row["error"] = rec.get("error", "")
        rows.append(row)
    return rows


def write_tables(g: Mapping, cells, keys, store: ResultStore, out_dir) -> dict:
    """Write ``results.csv`` (and ``results.parquet`` when pyarrow is installed), ``results.md`` and
    ``plot_<experiment>.png`` with every cell of the grid (those not run yet as ``pending``)."""
    out_dir = Path(out_dir)
    rows = _rows(cells, keys, store)
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    front = ["key", "status", "experiments", "label", *LABEL_FIELDS]
    head = []
    for fig, floor, _ in grid_cell.HEADLINE:
        head += [fig, f"{fig}_lo", f"{fig}_hi", floor]
    cols = front + [c for c in head if c in cols] + [c for c in cols if c not in front and c not in head]
    out = {}
    p = out_dir / "results.csv"
    with open(p, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in cols})
    out["csv"] = p
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        pass
    else:
        try:
            table = pa.table({c: [None if r.get(c) in ("", None) else r.get(c) for r in rows] for c in cols})
            pq.write_table(table, out_dir / "results.parquet")
            out["parquet"] = out_dir / "results.parquet"
        except (pa.ArrowException, TypeError, ValueError) as e:  # the CSV holds the same
            _log(f"results.parquet not written: {type(e).__name__}: {e}")
    out["md"] = out_dir / "results.md"
    out["md"].write_text(markdown_tables(g, rows))
    try:
        out.update(plot_experiments(g, rows, out_dir))
    except Exception as e:  # noqa: BLE001 - a plot that fails must not lose the tables
        _log(f"plots not written: {type(e).__name__}: {e}")
    return out


def _ci(r, k, spec=".2f") -> str:
    v = r.get(k)
    if v is None:
        return "-"
    lo, hi = r.get(f"{k}_lo"), r.get(f"{k}_hi")
    s = _f(v, spec)
    if lo is not None and hi is not None and math.isfinite(lo) and math.isfinite(hi):
        s += f" [{_f(lo, spec)}, {_f(hi, spec)}]"
    return s


def _varying(rows: Sequence[dict]) -> list[str]:
    return [f for f in LABEL_FIELDS if len({str(r[f]) for r in rows}) > 1]


_WHO = ("scope", "participant", "train_participants", "protocol", "test_series", "split_seed", "seed")


def _summary_table(rs: Sequence[dict], var: Sequence[str]) -> list[str]:
    """Per configuration, the mean over its finished cells (participants, seeds, held-out series) of
    the headline figures and floors, with the range over cells."""
    who = [f for f in var if f in _WHO]
    what = [f for f in var if f not in _WHO]
    ok = [r for r in rs if r["status"] == "ok"]
    if not who or not what or not ok:
        return []
    lines = [f"Mean over {', '.join(who)} (min to max over cells):", "",
             "| " + " | ".join(what + ["cells", "PCC mean", "floor", "RMSE cm", "floor RMSE cm"]) + " |",
             "|" + "---|" * (len(what) + 5)]
    groups: dict = {}
    for r in ok:
        groups.setdefault(tuple(str(r[f]) for f in what), []).append(r)
    for lab, grp in groups.items():
        def agg(k, spec=".2f"):
            v = [float(r[k]) for r in grp if r.get(k) is not None and math.isfinite(float(r[k]))]
            if not v:
                return "-"
            s = _f(sum(v) / len(v), spec)
            return s + (f" ({_f(min(v), spec)} to {_f(max(v), spec)})" if len(v) > 1 else "")
        lines.append("| " + " | ".join(list(lab) + [str(len(grp)), agg("pcc_mean_axis"), agg("floor_pcc_mean_axis"),
                                                   agg("rmse_cm"), agg("floor_rmse_cm")]) + " |")
    return lines + [""]


def markdown_tables(g: Mapping, rows: Sequence[dict]) -> str:
    """README-ready markdown: one table per experiment (a row per cell, its figures beside the
    training-mean floor with 95 % bootstrap intervals over the test lifts), then the failed cells."""
    n_ok = sum(r["status"] == "ok" for r in rows)
    n_fail = sum(r["status"] == "failed" for r in rows)
    lines = [f"# Grid `{g['name']}`", "",
             f"{len(rows)} cells: {n_ok} finished, {n_fail} failed, {len(rows) - n_ok - n_fail} not run. "
             "Midpoint PCC per axis and their mean, RMSE over the three axes; each beside the training-mean "
             "predictor on the same windows (floor; its PCC is 0 by definition); [95 % bootstrap interval "
             "over the test lifts].", ""]
    for name in g["experiments"]:
        rs = [r for r in rows if name in r["experiments"].split(";")]
        if not rs:
            continue
        var = _varying(rs) or ["model"]
        lines += [f"## {name}", "",
                  "| " + " | ".join(var + ["PCC x / y / z", "PCC mean [95 % CI]", "floor", "RMSE cm [95 % CI]",
                                           "floor RMSE cm", "test lifts", "wall s"]) + " |",
                  "|" + "---|" * (len(var) + 7)]
        for r in rs:
            lab = [str(r[f]) for f in var]
            if r["status"] != "ok":
                lines.append("| " + " | ".join(lab + [r["status"] + (": " + r["error"][:80] if r["error"] else ""),
                                                      "", "", "", "", "", _f(r.get("wall_s"), ".0f")]) + " |")
                continue
            lines.append("| " + " | ".join(lab + [
                f"{_f(r.get('pcc_x'), '.2f')} / {_f(r.get('pcc_y'), '.2f')} / {_f(r.get('pcc_z'), '.2f')}",
                _ci(r, "pcc_mean_axis"), _f(r.get("floor_pcc_mean_axis"), ".2f"), _ci(r, "rmse_cm"),
                _ci(r, "floor_rmse_cm"), str(r.get("n_test_lifts", "")), _f(r.get("wall_s"), ".0f")]) + " |")
        lines.append("")
        lines += _summary_table(rs, var)
    failed = [r for r in rows if r["status"] == "failed"]
    if failed:
        lines += ["## Failed cells", ""] + [f"- {r['label']}: {r['error']}" for r in failed] + [""]
    return "\n".join(lines)


def plot_experiments(g: Mapping, rows: Sequence[dict], out_dir) -> dict:
    """One PNG per experiment: midpoint PCC (mean of the axes) and RMSE of each configuration, one
    point per participant (and seed, series) with its bootstrap interval, beside the training-mean floor."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = {}
    for name in g["experiments"]:
        rs = [r for r in rows if name in r["experiments"].split(";") and r["status"] == "ok"]
        if not rs:
            continue
        var = _varying(rs)
        who = [f for f in var if f in ("scope", "participant", "train_participants", "protocol", "test_series",
                                       "split_seed", "seed")]
        what = [f for f in var if f not in who] or ["model"]
        configs = list(dict.fromkeys(" ".join(str(r[f]) for f in what) for r in rs))
        groups = list(dict.fromkeys(" ".join(f"{f}={r[f]}" for f in who) for r in rs))
        fig, axes = plt.subplots(1, 2, figsize=(max(8, 1.1 * len(configs) + 5), 4.2))
        width = 0.8 / max(1, len(groups))
        for gi, grp in enumerate(groups):
            sel = [r for r in rs if " ".join(f"{f}={r[f]}" for f in who) == grp]
            for ax, k, floor in ((axes[0], "pcc_mean_axis", "floor_pcc_mean_axis"), (axes[1], "rmse_cm", "floor_rmse_cm")):
                xs, ys, lo, hi, fl = [], [], [], [], []
                for r in sel:
                    xs.append(configs.index(" ".join(str(r[f]) for f in what)) - 0.4 + width * (gi + 0.5))
                    ys.append(r[k])
                    a, b = r.get(f"{k}_lo"), r.get(f"{k}_hi")
                    lo.append(r[k] - a if a is not None and math.isfinite(a) else 0.0)
                    hi.append(b - r[k] if b is not None and math.isfinite(b) else 0.0)
                    fl.append(r.get(floor))
                ax.errorbar(xs, ys, yerr=[lo, hi], fmt="o", ms=4, capsize=2, label=grp or "cells")
                ax.scatter(xs, fl, marker="_", s=120, color="k", zorder=3,
                           label="training-mean floor" if gi == 0 else None)
        for ax, yl in ((axes[0], "midpoint PCC (mean of x, y, z)"), (axes[1], "midpoint RMSE (cm)")):
            ax.set_xticks(range(len(configs)))
            ax.set_xticklabels(configs, rotation=30, ha="right", fontsize=8)
            ax.set_ylabel(yl)
            ax.grid(alpha=0.3)
        axes[0].axhline(0.0, color="0.5", lw=0.6)
        axes[1].legend(fontsize=7, loc="best")
        fig.suptitle(f"grid {g['name']}: {name} (test lifts; bars: 95 % bootstrap interval over lifts)")
        fig.tight_layout()
        p = Path(out_dir) / f"plot_{name}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        out[f"plot_{name}"] = p
    return out


# ---------------------------------------------------------------------------------------------- command

def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m bci_learning.grid", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)

    def common(sp):
        sp.add_argument("--grid", required=True, help="a grid name (config/grids/<name>.yaml: paper, small) or a YAML file")
        sp.add_argument("--data", default=None, help="dataset folder (P1/ ..) or 'standin' (default: the grid's)")
        sp.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a cell default (epochs=2), a grid key (participants=[3,4]), an experiment axis "
                             "(experiments.models.scope=within) or a stand-in setting (standin.series=[1]); repeatable")
        sp.add_argument("--only", nargs="+", default=[], metavar="EXPERIMENT", help="run only these experiments")

    sp = sub.add_parser("run", help="run the grid's unfinished cells and write the tables")
    common(sp)
    sp.add_argument("--out", required=True, help="results folder (the same folder resumes)")
    sp.add_argument("--address", default=None,
                    help="a running Ray cluster: 'auto', 'ray://host:10001', 'host:6379' (default: a local instance)")
    sp.add_argument("--serial", action="store_true", help="run the cells in this process, one at a time, without Ray")
    sp.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray instance (default: every core)")
    sp.add_argument("--threads", type=int, default=0,
                    help="CPUs and torch threads per cell (default: 1 on Ray, every core with --serial)")
    sp.add_argument("--retry-failed", action="store_true", help="run again the cells recorded as failed")
    sp.add_argument("--no-progress", action="store_true", help="no progress bar (still a line per cell)")
    sp = sub.add_parser("list", help="print the grid's cells without running them")
    common(sp)
    sp = sub.add_parser("table", help="rewrite the tables and plots from a results folder")
    common(sp)
    sp.add_argument("--out", required=True)
    return ap


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    try:
        if a.command == "run":
            for name, v in (("--threads", a.threads), ("--num-cpus", a.num_cpus)):
                if v is not None and v < 0:
                    raise ValueError(f"{name} must be >= 0, got {v}")
            run = run_grid(a.grid, a.out, data=a.data, address=a.address, serial=a.serial, num_cpus=a.num_cpus,
                           threads=a.threads, retry_failed=a.retry_failed, only=a.only,
                           progress=not a.no_progress, overrides=a.overrides)
            return 130 if run.interrupted else 0
        g = load_grid(a.grid, a.overrides)
        if a.only:
            g["experiments"] = {k: v for k, v in g["experiments"].items() if k in a.only}
        participants = grid_participants(g)
        st = g["standin"]
        data = a.data or g["data"]
        if a.command == "list" and str(data) == "standin":  # the stand-in's series are known: generate nothing
            series = [int(s) for s in st.get("series", [1, 2, 3])]
            root, cells = "standin (not generated)", expand_grid(g, lambda p: series)
        else:
            root = grid_cell.dataset_root(data, participants, standin_series=st.get("series", [1, 2, 3]),
                                          standin_seed=int(st.get("seed", 0)), standin_lifts=int(st.get("lifts", 0)))
            cells = expand_grid(g, lambda p: grid_cell.participant_series(root, p))
        if a.command == "list":
            per = {}
            for _, exps in cells:
                for e in exps:
                    per[e] = per.get(e, 0) + 1
            for c, exps in cells:
                print(f"{cell_label(c)}  [{', '.join(exps)}]")
            print(f"{len(cells)} cells ({', '.join(f'{k}: {v}' for k, v in per.items())}); data {root}")
            return 0
        fingerprints = {p: grid_cell.data_fingerprint(root, p) for p in participants}
        keys = [cell_key(c, fingerprints) for c, _ in cells]
        tables = write_tables(g, cells, keys, ResultStore(a.out), a.out)
        print("tables: " + ", ".join(str(p) for p in tables.values()))
        return 0
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
