"""The run's preparation (data, default models, the report's timing baseline) in a child process.

Preparing the default models trains them on first use, with PyTorch; done in the runner's own process,
that left torch and its libraries (its CUDA libraries, on a CUDA build) in the runner for the whole
run, 1.37 GB at the first run's peak. :func:`prepare_in_child` runs :func:`pipeline.prepare.prepare` in a
fresh Python process instead and hands back what it prepared (the checkpoints' paths, the data folder,
the replayed lifts) and the configuration as it left it (a recording without sensors switches the
copilot to EEG alone), with the child's peak resident memory: the runner itself never imports torch.
The child's output (progress bars, log lines) goes to the runner's terminal as it comes; a refusal
(a missing checkpoint, a bad selection of lifts) comes back as the same exception with the same
message.
"""
from __future__ import annotations

import os
import pickle
import resource
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

__all__ = ["prepare_in_child", "peak_rss_mib"]

ROOT = Path(__file__).resolve().parents[1]
#: The exceptions of a refusal, raised again in the runner as they were raised in the child.
_REFUSALS = {"FileNotFoundError": FileNotFoundError, "ValueError": ValueError}


def peak_rss_mib(who: int = resource.RUSAGE_SELF) -> float:
    """The peak resident memory of this process (or of its waited-for children), MiB (Linux: kB)."""
    return resource.getrusage(who).ru_maxrss / 1024.0


def prepare_in_child(cfg: dict, nodes: list[str]) -> tuple[dict, dict]:
    """:func:`pipeline.prepare.prepare` ``(cfg, log, nodes)`` in a child process.

    Parameters
    ----------
    cfg : dict
        The run's configuration; updated in place with the child's changes to it.
    nodes : list of str
        The nodes this host runs (what to prepare for).

    Returns
    -------
    (prepared, preparation)
        What ``prepare`` returned, and facts of the child: ``peak_rss_mib``, ``wall_s``, ``pid``.

    Raises
    ------
    FileNotFoundError, ValueError
        The child's refusal, with its message.
    RuntimeError
        The child failed otherwise (its traceback in the message) or died.
    """
    with tempfile.TemporaryDirectory(prefix="bci_prepare_") as tmp:
        inp, out = Path(tmp) / "in.pkl", Path(tmp) / "out.pkl"
        inp.write_bytes(pickle.dumps(dict(cfg=cfg, nodes=list(nodes))))
        code = (f"import sys; sys.path.insert(0, {str(ROOT)!r}); "
                f"from pipeline.preparation import _child; _child({str(inp)!r}, {str(out)!r})")
        t0 = time.monotonic()
        proc = subprocess.Popen([sys.executable, "-c", code], env=dict(os.environ))
        try:
            rc = proc.wait()
        except BaseException:  # Ctrl-C reaches the child too; whatever stops the runner stops it
            proc.kill()
            proc.wait()
            raise
        if not out.is_file():
            raise RuntimeError(f"the preparation's process ended with exit code {rc} and no result")
        res = pickle.loads(out.read_bytes())
    preparation = dict(peak_rss_mib=round(res["peak_rss_mib"], 1), wall_s=round(time.monotonic() - t0, 1),
                       pid=proc.pid)
    if "error" in res:
        kind, message = res["error"]
        if kind in _REFUSALS:
            raise _REFUSALS[kind](message)
        raise RuntimeError(f"preparing the run failed:\n{message}")
    cfg.clear()
    cfg.update(res["cfg"])
    return res["prepared"], preparation


def _child(inp: str, out: str) -> None:
    """The child's side: prepare, then write the result (or the refusal, or the traceback) to ``out``."""
    def log(msg):
        print(f"[pipeline] {msg}", flush=True)

    job = pickle.loads(Path(inp).read_bytes())
    cfg = job["cfg"]
    try:
        from pipeline.prepare import prepare

        prepared = prepare(cfg, log, job["nodes"])
        res = dict(prepared=prepared, cfg=cfg)
    except tuple(_REFUSALS.values()) as e:
        kind = next(k for k, t in _REFUSALS.items() if isinstance(e, t))
        res = dict(error=(kind, str(e)))
    except Exception:
        res = dict(error=("crash", traceback.format_exc()))
    res["peak_rss_mib"] = peak_rss_mib()
    Path(out).write_bytes(pickle.dumps(res))
