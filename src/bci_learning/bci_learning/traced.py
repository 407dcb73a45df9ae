"""Networks for streaming inference: traced and frozen with TorchScript.

A node decodes one window at a time, and for a network this small most of an eager forward pass is
Python: the modules' calls, their argument checks, the dispatcher. :func:`traced_for_inference` records
the forward pass once (``torch.jit.trace``) and freezes it (the weights folded in as constants, batch
norm into the convolutions, dropout gone), which runs the same arithmetic in about 60 % of the time
(the default decoder on one window, one thread: 0.87 -> 0.56 ms). The batch size stays free. A network
whose trace does not reproduce its eager output on a test batch, or cannot be traced at all, is used
as it is.

TorchScript is deprecated in PyTorch 2.x (in favour of ``torch.compile``, which on a CPU needs a C++
compiler and tens of seconds at start-up) but still shipped and maintained; where a PyTorch no longer
has it, the eager network runs (``runtime:=eager`` on the nodes chooses that anyway).

Offline evaluation and training keep the eager networks: the traced one is what the nodes run.
"""
from __future__ import annotations

import warnings
from typing import Callable, Sequence

import torch

__all__ = ["traced_for_inference", "traced_eeg_emg"]


class _Call(torch.nn.Module):
    """``fn(*inputs)`` as a module (a method of a network, or a call with a None argument)."""

    def __init__(self, owner: torch.nn.Module, fn: Callable):
        super().__init__()
        self.owner = owner
        self._fn = fn

    def forward(self, *inputs):
        return self._fn(*inputs)


def traced_for_inference(owner: torch.nn.Module, fn: Callable, example_shapes: Sequence[tuple],
                         log: Callable[[str], None] | None = None) -> Callable:
    """``fn`` (a forward pass of ``owner``'s, tensors in, one tensor out) traced and frozen for inference.

    Parameters
    ----------
    owner : torch.nn.Module
        The network whose parameters ``fn`` uses; put in eval mode.
    fn : callable
        ``fn(*tensors) -> tensor``, e.g. ``lambda eeg: net(eeg, None)`` or ``critic.embed``.
    example_shapes : sequence of tuples
        The shapes of ``fn``'s inputs for a batch of 2 (float32, on ``owner``'s device).
    log : callable, optional
        Told (one line) why the eager ``fn`` is returned instead.

    Returns
    -------
    callable
        The traced function, or ``fn`` itself when tracing failed or changed the result. Call it under
        ``torch.no_grad()``.
    """
    owner.eval()
    try:
        device = next(owner.parameters()).device
    except StopIteration:
        device = torch.device("cpu")
    gen = torch.Generator().manual_seed(0)
    examples = [tuple(torch.randn(*s, generator=gen).to(device) for s in example_shapes),
                tuple(torch.randn(1, *s[1:], generator=gen).to(device) for s in example_shapes),
                tuple(torch.randn(5, *s[1:], generator=gen).to(device) for s in example_shapes)]
    try:
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            warnings.simplefilter("ignore", DeprecationWarning)  # torch.jit's own notice, once per call
            # one call first: what a module computes once and caches on its first call (the positional
            # code of the attention networks) is then a constant of the trace, not recomputed per call
            fn(*examples[1])
            traced = torch.jit.freeze(torch.jit.trace(_Call(owner, fn).eval(), examples[0], check_trace=False))
            for ex in examples + examples:  # also warms it up: its first calls optimise the graph
                want, got = fn(*ex), traced(*ex)
                if got.shape != want.shape or not torch.allclose(got, want, rtol=1e-4, atol=1e-5):
                    err = float((got - want).abs().max()) if got.shape == want.shape else float("nan")
                    raise RuntimeError(f"the trace differs from the network by up to {err:.3g} "
                                       f"on a batch of {ex[0].shape[0]}")
    except Exception as e:
        if log is not None:
            log(f"{type(owner).__name__}: running eager ({type(e).__name__}: {e})")
        return fn
    return traced


def traced_eeg_emg(net: torch.nn.Module, n_eeg: int, n_emg: int, window: int,
                   log: Callable[[str], None] | None = None) -> Callable | None:
    """A network called ``net(eeg, emg or None)`` (the decoders, the copilot's label model) traced for
    windows of ``n_eeg`` (and ``n_emg``, 0 = EEG only) channels of ``window`` samples: a callable
    ``(eeg, emg=None) -> tensor``, or None where the eager network stays (``log`` told why)."""
    if n_emg:
        fn, shapes = net, [(2, n_eeg, window), (2, n_emg, window)]
    else:
        fn, shapes = (lambda eeg: net(eeg, None)), [(2, n_eeg, window)]
    traced = traced_for_inference(net, fn, shapes, log=log)
    if traced is fn:
        return None
    return traced if n_emg else (lambda eeg, emg=None: traced(eeg))
