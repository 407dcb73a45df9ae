"""Offscreen OpenGL for MuJoCo without crashing torch: the one place where the two meet.

Why. Without a GPU the simulator renders through Mesa's OSMesa (``MUJOCO_GL=osmesa``). Then
``import mujoco`` loads ``libOSMesa`` through PyOpenGL with ``RTLD_GLOBAL``, and with it the system's
``libLLVM`` (Mesa's llvmpipe JIT). The CUDA build of torch brings triton, whose ``libtriton.so`` carries its
own, newer LLVM under the same symbol names; torch imports it lazily (``torch.optim`` -> ``torch._dynamo``
-> ``import triton``). Loaded after Mesa's LLVM, libtriton's static initialisers bind to Mesa's global LLVM
symbols instead of its own and the process dies with a segmentation fault (in ``llvm::DebugCounter``).
Loaded before Mesa, both work: Mesa's references to its LLVM are versioned and keep to it.

So :func:`prepare`, run when ``mujoco_sim_node`` is imported, loads libtriton first when triton is
installed (torch's CUDA build), OSMesa is the backend, and OSMesa is not loaded yet. With torch's CPU build
(no triton) it does nothing. A process that loaded OSMesa before this package (``import mujoco`` first,
with ``MUJOCO_GL=osmesa``) cannot be repaired any more: it gets a warning naming the fix.
"""
from __future__ import annotations

import importlib.util
import os
import sys
import warnings

#: What :func:`prepare` did in this process: ``"not needed"``, ``"triton loaded first"`` or ``"too late"``.
status = "not prepared"


def _osmesa_selected() -> bool:
    return os.environ.get("MUJOCO_GL", "").strip().lower() == "osmesa"


def _osmesa_loaded() -> bool:
    return any(m in sys.modules for m in ("OpenGL.osmesa", "mujoco.osmesa"))


def prepare() -> str:
    """Load triton's LLVM before Mesa's when both will be in this process; return what was done."""
    global status
    if status != "not prepared" and status != "too late":
        return status
    if not _osmesa_selected() or importlib.util.find_spec("triton") is None:
        status = "not needed"
    elif _osmesa_loaded():
        if "triton._C.libtriton" not in sys.modules:
            warnings.warn(
                "MuJoCo's OSMesa backend was loaded before mujoco_sim_node, and triton (torch's CUDA build) "
                "is installed: a later torch optimiser in this process will crash. Import mujoco_sim_node "
                "before mujoco, or use the CPU build of torch (see the README's troubleshooting).",
                RuntimeWarning, stacklevel=3)
            status = "too late"
        else:
            status = "triton loaded first"
    else:
        import triton._C.libtriton  # noqa: F401  (its LLVM first; see the module docstring)
        status = "triton loaded first"
    return status
