"""Neural decoders of hand position from EEG (and EMG) windows, built by name from a JSON-able config.

Every model maps ``forward(eeg (B, C, T), emg (B, C_emg, T) or None) -> (B, n_outputs)``.

Names
-----
cnn_attention
    The CNN-attention network, sized for a CPU (the default).
paper
    The same network with the seed authors' sizes (~1.38 M parameters at 32 x 250).
eegnet, deepconvnet, eegtcnet
    Convolutional baselines (Lawhern et al. 2018; Schirrmeister et al. 2017; Ingolfsson et al. 2020).
transformer
    A transformer encoder on linearly embedded patches, without a convolutional front.

Examples
--------
>>> config = model_config("cnn_attention", n_samples=500, use_se=False)
>>> model = build_model(**config)          # the same architecture, e.g. from a checkpoint's JSON
"""
from __future__ import annotations

import inspect
import numbers
from typing import Any

from torch import nn

from .cnn_attention import CNNAttention
from .deepconvnet import DeepConvNet
from .eegnet import EEGNet
from .eegtcnet import EEGTCNet
from .transformer import EEGTransformer

__all__ = [
    "MODEL_NAMES", "DEFAULT_MODEL", "build_model", "model_config", "count_parameters",
    "CNNAttention", "EEGNet", "DeepConvNet", "EEGTCNet", "EEGTransformer",
]

#: Sizes of the seed authors' CNN-attention network (input 32 x 250 at 500 Hz).
PAPER_SIZES: dict[str, Any] = dict(
    n_filters_time=16, kernel_length_time=63, input_pool_length=1, branch_kernels=(5, 7, 9, 11),
    n_filters_branch=32, n_filters_fusion=128, pool_length=2, separable=False, se_reduction=4,
    embed_dim=256, n_heads=8, n_attention_layers=1, positional_encoding="none", n_hidden=128,
)

_CLASSES: dict[str, type[nn.Module]] = {
    "cnn_attention": CNNAttention,
    "paper": CNNAttention,
    "eegnet": EEGNet,
    "deepconvnet": DeepConvNet,
    "eegtcnet": EEGTCNet,
    "transformer": EEGTransformer,
}
_NAME_DEFAULTS: dict[str, dict[str, Any]] = {"paper": PAPER_SIZES}

MODEL_NAMES: tuple[str, ...] = tuple(_CLASSES)
DEFAULT_MODEL = "cnn_attention"
SIGNAL_DEFAULTS: dict[str, int] = dict(n_eeg_channels=32, n_samples=250, n_outputs=6, n_emg_channels=0)


def _architecture_defaults(name: str) -> dict[str, Any]:
    """Keyword-only constructor arguments of the model's class, with the name's own sizes on top."""
    signature = inspect.signature(_CLASSES[name].__init__)
    defaults = {
        p.name: p.default for p in signature.parameters.values()
        if p.kind is inspect.Parameter.KEYWORD_ONLY and p.name != "model_name"
    }
    defaults.update(_NAME_DEFAULTS.get(name, {}))
    return defaults


def _check_name(name: Any) -> None:
    if name not in _CLASSES:
        raise ValueError(f"unknown model name {name!r}; allowed: {', '.join(MODEL_NAMES)}")


def _coerce(name: str, key: str, value: Any, default: Any) -> Any:
    """Check one config value against the type of its default; return it in canonical form."""
    where = f"model '{name}': {key}"
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"{where} must be True or False, got {value!r}")
        return value
    if isinstance(default, numbers.Integral):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise ValueError(f"{where} must be an integer, got {value!r}")
        lowest = 0 if key == "n_emg_channels" else 1
        if value < lowest:
            raise ValueError(f"{where} must be >= {lowest}, got {value}")
        return int(value)
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ValueError(f"{where} must be a number, got {value!r}")
        if "drop_prob" in key:
            if not 0.0 <= value < 1.0:
                raise ValueError(f"{where} is a dropout probability and must be in [0, 1), got {value}")
        elif value <= 0:
            raise ValueError(f"{where} must be > 0, got {value}")
        return float(value)
    if isinstance(default, tuple):
        if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
            raise ValueError(f"{where} must be a sequence of positive integers, got {value!r}")
        items = tuple(value)
        if not items or any(isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < 1 for v in items):
            raise ValueError(f"{where} must be a non-empty sequence of positive integers, got {value!r}")
        return [int(v) for v in items]
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ValueError(f"{where} must be a string, got {value!r}")
        return value
    return value


def model_config(name: str = DEFAULT_MODEL, **overrides: Any) -> dict[str, Any]:
    """The complete, JSON-able configuration of a model: its name, signal sizes and every layer size.

    Parameters
    ----------
    name : str
        One of :data:`MODEL_NAMES`.
    **overrides
        ``n_eeg_channels``, ``n_samples`` (window, samples), ``n_outputs``, ``n_emg_channels`` (0 for EEG
        only) and any architecture argument of the model's class (e.g. ``use_se=False``,
        ``use_attention=False``, ``branch_kernels=(7,)`` for the ablations of ``cnn_attention``).

    Returns
    -------
    dict
        ``{'name': name, 'n_eeg_channels': ..., 'n_samples': ..., 'n_outputs': ..., 'n_emg_channels': ...,
        <architecture arguments>}``; sequences are lists. ``build_model(**config)`` rebuilds the model.

    Raises
    ------
    ValueError
        Unknown name (the message lists the allowed ones), unknown argument (lists the allowed ones) or a
        value of the wrong type or range.
    """
    _check_name(name)
    architecture = _architecture_defaults(name)
    allowed = {**SIGNAL_DEFAULTS, **architecture}
    unknown = sorted(set(overrides) - set(allowed))
    if unknown:
        raise ValueError(
            f"model '{name}' has no argument(s) {', '.join(unknown)}; allowed: {', '.join(allowed)}"
        )
    config: dict[str, Any] = {"name": name}
    for key, default in allowed.items():
        config[key] = _coerce(name, key, overrides.get(key, default), default)
    return config


def build_model(
    name: str = DEFAULT_MODEL,
    *,
    n_eeg_channels: int = 32,
    n_samples: int = 250,
    n_outputs: int = 6,
    n_emg_channels: int = 0,
    **overrides: Any,
) -> nn.Module:
    """Build a decoder by name.

    Parameters
    ----------
    name : str
        One of :data:`MODEL_NAMES`.
    n_eeg_channels : int
        EEG electrodes.
    n_samples : int
        Window length, in samples (EEG and EMG at the same rate, 500 Hz for WAY-EEG-GAL).
    n_outputs : int
        Regression outputs (6: index then thumb x, y, z).
    n_emg_channels : int
        EMG channels resampled to the EEG rate; 0 for EEG only.
    **overrides
        Architecture arguments (see :func:`model_config`).

    Returns
    -------
    torch.nn.Module
        ``forward(eeg (B, n_eeg_channels, n_samples), emg (B, n_emg_channels, n_samples) or None)
        -> (B, n_outputs)``. Its ``config`` attribute holds :func:`model_config`'s dict.

    Raises
    ------
    ValueError
        Unknown name or argument, a bad value, or a window too short for the architecture (the message
        gives the shortest window it accepts).
    """
    config = model_config(
        name, n_eeg_channels=n_eeg_channels, n_samples=n_samples, n_outputs=n_outputs,
        n_emg_channels=n_emg_channels, **overrides,
    )
    kwargs = {k: (tuple(v) if isinstance(v, list) else v) for k, v in config.items() if k != "name"}
    model = _CLASSES[name](**kwargs, model_name=name)
    model.config = config
    return model


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters of ``model``."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
