"""Inference runtimes for the nodes: ONNX Runtime (the default), TorchScript or eager PyTorch.

A node decodes a window or a few at a time, and for a network this small most of PyTorch's time per
window is its own cost per operation (dispatch, argument checks, allocation), not arithmetic. At node
start, :func:`prepare_for_inference` exports the loaded network to ONNX (``torch.onnx.export``, into
memory) and serves it with ONNX Runtime: one intra-op thread (the calling thread), every graph
optimisation (batch norm folded into the convolutions, fused kernels, a blocked memory layout), the
batch axis free. The export is checked before it is used: on batches of 1, 2, 5 and 16 random windows
its outputs must equal the PyTorch network's within :data:`ATOL` (absolute), or the network falls back,
to TorchScript (:mod:`bci_learning.traced`) and then to eager PyTorch, with one line to ``log`` saying
why. The networks export an equivalent graph that ONNX Runtime runs faster (``bci_learning.models.exported``:
the CNN-attention network's convolutions, BatchNorms, squeeze-and-excitation and embedding as a few matrix
products, channels last; ``bci_learning.models.blocks``: the pooling as one ``AveragePool``, the ELU
through a vectorised exponential, the attention with its shapes fixed but for the batch); the PyTorch
forward pass, the checkpoints and the training are those of the eager network.

Runtimes (a node's ``runtime`` parameter): ``onnx`` (needs the ``onnxruntime`` and ``onnx`` packages, a
CPU device), ``torchscript`` (traced and frozen) and ``eager``.
"""
from __future__ import annotations

import io
import warnings
from typing import Callable, Sequence

import numpy as np
import torch

from .traced import _Call  # fn(*inputs) as a module: what both the tracer and the exporter take

__all__ = ["RUNTIMES", "ATOL", "onnx_unavailable", "default_runtime", "check_runtime", "OnnxFunction",
           "exported_for_inference", "prepare_for_inference", "prepare_eeg_emg"]

#: The runtimes a node can run its networks on, fastest first.
RUNTIMES = ("onnx", "torchscript", "eager")
#: Largest absolute difference from the PyTorch network's outputs an exported network may show.
ATOL = 1e-5
_CHECK_BATCHES = (1, 2, 5, 16)
_OPSET = 17


def onnx_unavailable() -> str | None:
    """Why ONNX Runtime cannot serve the networks here (a package missing), or None when it can."""
    try:
        import onnx  # noqa: F401  - the exporter writes its protobuf
        import onnxruntime  # noqa: F401
    except ImportError as e:
        return f"{e.name or 'onnxruntime'} is not installed (pip install onnxruntime onnx)"
    return None


def default_runtime() -> str:
    """``onnx`` where ONNX Runtime is installed, else ``torchscript``."""
    return "onnx" if onnx_unavailable() is None else "torchscript"


def check_runtime(runtime: str, name: str = "runtime") -> str:
    """``runtime`` when it is one of :data:`RUNTIMES`; a ValueError naming them otherwise."""
    if runtime not in RUNTIMES:
        raise ValueError(f"parameter {name!r} must be one of {', '.join(RUNTIMES)}, got {runtime!r}")
    return runtime


class OnnxFunction:
    """An exported network served by ONNX Runtime, called as the PyTorch one: CPU float32 tensors in
    (the batch first; a None, the EMG of an EEG-only network, is no input), one tensor out (sharing the
    runtime's output buffer, no copy)."""

    def __init__(self, model: bytes, n_inputs: int):
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1  # the calling thread only: a node's cores are its executor's too
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        opts.log_severity_level = 3  # errors only
        # no arena: it would keep the largest batch's buffers for good (a catching-up decoder's batch of 256
        # grew it by ~120 MB); plain allocations cost the same time per window here
        opts.enable_cpu_mem_arena = False
        self.session = ort.InferenceSession(model, opts, providers=["CPUExecutionProvider"])
        self.input_names = [i.name for i in self.session.get_inputs()]
        if len(self.input_names) != n_inputs:
            raise RuntimeError(f"the exported graph takes {len(self.input_names)} inputs, not {n_inputs}")
        self.model = model  # the ONNX graph (a protobuf, tens of kB)

    def __call__(self, *inputs: torch.Tensor | None) -> torch.Tensor:
        given = [t for t in inputs if t is not None]
        if len(given) != len(self.input_names):
            raise ValueError(f"the exported network takes {len(self.input_names)} tensors, got {len(given)}")
        feed = {n: np.ascontiguousarray(t.detach().numpy(), dtype=np.float32) for n, t in zip(self.input_names, given)}
        return torch.from_numpy(self.session.run(None, feed)[0])


def _examples(example_shapes: Sequence[tuple], device) -> list[tuple]:
    """Random float32 inputs of every check batch size, seeded (the same on every start)."""
    gen = torch.Generator().manual_seed(0)
    return [tuple(torch.randn(b, *s[1:], generator=gen).to(device) for s in example_shapes)
            for b in _CHECK_BATCHES]


def exported_for_inference(owner: torch.nn.Module, fn: Callable, example_shapes: Sequence[tuple],
                           log: Callable[[str], None] | None = None) -> OnnxFunction | None:
    """``fn`` (a forward pass of ``owner``'s, tensors in, one tensor out) exported to ONNX and served by
    ONNX Runtime, or None (``log`` told why in one line) when the runtime is not installed, ``owner``
    is not on the CPU, the export fails or its outputs differ from ``fn``'s by more than :data:`ATOL`.

    Parameters
    ----------
    owner : torch.nn.Module
        The network whose parameters ``fn`` uses; put in eval mode (and left in it).
    fn : callable
        ``fn(*tensors) -> tensor``, e.g. ``lambda eeg: net(eeg, None)`` or ``critic.embed``.
    example_shapes : sequence of tuples
        The shapes of ``fn``'s inputs for a batch of 2 (float32); the first axis is left free.
    log : callable, optional
        Told (one line) why None is returned.
    """
    owner.eval()
    why = onnx_unavailable()
    device = next(owner.parameters(), torch.zeros(0)).device
    if why is None and device.type != "cpu":
        why = f"the network is on {device} (ONNX Runtime serves it on the CPU)"
    if why is None:
        try:
            return _export_and_check(owner, fn, example_shapes)
        except Exception as e:
            why = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
        finally:
            owner.eval()  # the exporter restores the mode it found; the owner stays in eval mode
    if log is not None:
        log(f"{type(owner).__name__}: not on ONNX Runtime ({why})")
    return None


def _export_and_check(owner: torch.nn.Module, fn: Callable, example_shapes: Sequence[tuple]) -> OnnxFunction:
    """The export of ``fn`` checked on every batch size of :data:`_CHECK_BATCHES` (a RuntimeError saying
    by how much it differs otherwise)."""
    examples = _examples(example_shapes, torch.device("cpu"))
    names = [f"input_{i}" for i in range(len(example_shapes))]
    buf = io.BytesIO()
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the tracer's notes on shapes it records as constants
        # one call first: what a module computes once and caches (the positional code of the attention
        # networks) is then a constant of the graph
        fn(*examples[0])
        torch.onnx.export(_Call(owner, fn).eval(), examples[1], buf, input_names=names, output_names=["output"],
                          dynamic_axes={n: {0: "batch"} for n in names + ["output"]}, opset_version=_OPSET,
                          do_constant_folding=True, dynamo=False)
    exported = OnnxFunction(buf.getvalue(), len(names))
    with torch.no_grad():
        for ex in examples:
            want, got = fn(*ex).numpy(), exported(*ex).numpy()
            err = float(np.abs(got - want).max()) if got.shape == want.shape else float("nan")
            if not err <= ATOL:
                raise RuntimeError(f"its outputs differ from PyTorch's by up to {err:.3g} (more than {ATOL:g}) "
                                   f"on a batch of {ex[0].shape[0]}" if got.shape == want.shape else
                                   f"its output has shape {got.shape}, PyTorch's {want.shape}")
    return exported


def prepare_for_inference(owner: torch.nn.Module, fn: Callable, example_shapes: Sequence[tuple], runtime: str,
                          log: Callable[[str], None] | None = None) -> tuple[Callable, str]:
    """``fn`` on the runtime asked for, or on the next one down where it is unavailable.

    Parameters
    ----------
    owner, fn, example_shapes, log
        As for :func:`exported_for_inference`.
    runtime : {'onnx', 'torchscript', 'eager'}
        The runtime asked for; ``onnx`` falls back to ``torchscript``, which falls back to ``eager``
        (``log`` told why, one line each).

    Returns
    -------
    (callable, str)
        What to call (under ``torch.no_grad()``) and the runtime it runs on.
    """
    check_runtime(runtime)
    if runtime == "onnx":
        exported = exported_for_inference(owner, fn, example_shapes, log=log)
        if exported is not None:
            return exported, "onnx"
        runtime = "torchscript"
    if runtime == "torchscript":
        from .traced import traced_for_inference

        traced = traced_for_inference(owner, fn, example_shapes, log=log)
        if traced is not fn:
            return traced, "torchscript"
    owner.eval()
    return fn, "eager"


def prepare_eeg_emg(net: torch.nn.Module, n_eeg: int, n_emg: int, window: int, runtime: str,
                    log: Callable[[str], None] | None = None) -> tuple[Callable, str]:
    """A network called ``net(eeg, emg or None)`` (the decoders, the copilot's label model) prepared for
    windows of ``n_eeg`` (and ``n_emg``, 0 = EEG only) channels of ``window`` samples on ``runtime``
    (see :func:`prepare_for_inference`): ``(callable (eeg, emg=None) -> tensor, runtime used)``."""
    if n_emg:
        fn, shapes = net, [(2, n_eeg, window), (2, n_emg, window)]
    else:
        fn, shapes = (lambda eeg: net(eeg, None)), [(2, n_eeg, window)]
    prepared, used = prepare_for_inference(net, fn, shapes, runtime, log=log)
    if used in ("eager", "onnx"):  # the network itself, or its export (which takes the None as no input)
        return (net if used == "eager" else prepared), used
    return (prepared, used) if n_emg else ((lambda eeg, emg=None: prepared(eeg)), used)
