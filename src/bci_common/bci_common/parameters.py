"""Parameter declaration with descriptors, for every node of the graph.

A node lists its parameters once, as a mapping ``name -> (default, description)`` (or
``(default, description, options)``, options ``{"type": "integer[]", "dynamic_typing": True}``), and calls
:func:`declare_parameters`: each parameter is declared with a ``ParameterDescriptor`` holding its
description and type, so ``ros2 param describe`` tells a user what it means, and the READMEs' parameter
tables are generated from the same mapping (:mod:`bci_common.paramdoc`). A description starts with the
unit where the value has one (``"s between /diagnostics messages"``).

The spec helpers (:func:`parameter_specs`, :func:`unit_of`) are ROS-free; :func:`declare_parameters` needs rclpy.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

__all__ = ["ParameterSpec", "parameter_specs", "declare_parameters", "type_name_of", "unit_of"]

_TYPES = ("bool", "integer", "double", "string", "bool[]", "integer[]", "double[]", "string[]")
#: name suffix -> unit, for the tables (the description says more)
_UNIT_SUFFIXES = (("_ms", "ms"), ("_s", "s"), ("_hz", "Hz"), ("_deg", "deg"), ("_m", "m"), ("_n", "N"),
                  ("_kg", "kg"))


@dataclass(frozen=True)
class ParameterSpec:
    """One declared parameter: name, default, description, ROS type name and whether its type may vary."""

    name: str
    default: object
    description: str
    type: str
    dynamic_typing: bool = False

    @property
    def unit(self) -> str:
        return unit_of(self.name)


def type_name_of(value) -> str:
    """The ROS parameter type name of a default value ('bool', 'integer', ..., 'string[]')."""
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "double"
    if isinstance(value, str):
        return "string"
    if isinstance(value, (list, tuple)) and value:
        inner = {type_name_of(v) for v in value}
        if inner == {"integer", "double"}:
            inner = {"double"}
        if len(inner) == 1 and "[" not in next(iter(inner)):
            return next(iter(inner)) + "[]"
    raise ValueError(f"cannot infer a parameter type from the default {value!r}; give options={{'type': ...}}")


def unit_of(name: str) -> str:
    """The unit a parameter's name carries (``timeout_s`` -> 's'), or ''."""
    for suffix, unit in _UNIT_SUFFIXES:
        if name.endswith(suffix):
            return unit
    return ""


def parameter_specs(params: Mapping[str, tuple]) -> list[ParameterSpec]:
    """The :class:`ParameterSpec` of each entry of a node's parameter mapping, in order.

    Raises ValueError naming the parameter when an entry is malformed or its type cannot be told.
    """
    specs = []
    for name, entry in params.items():
        if isinstance(entry, ParameterSpec):
            specs.append(entry)
            continue
        if not isinstance(entry, tuple) or len(entry) not in (2, 3) or not isinstance(entry[1], str):
            raise ValueError(f"parameter {name!r}: expected (default, description[, options]), got {entry!r}")
        default, description = entry[0], entry[1]
        options = dict(entry[2]) if len(entry) == 3 else {}
        unknown = set(options) - {"type", "dynamic_typing"}
        if unknown:
            raise ValueError(f"parameter {name!r}: unknown options {sorted(unknown)}; allowed: type, dynamic_typing")
        try:
            typ = options.get("type") or type_name_of(default)
        except ValueError as e:
            raise ValueError(f"parameter {name!r}: {e}") from e
        if typ not in _TYPES:
            raise ValueError(f"parameter {name!r}: type {typ!r} is not one of {list(_TYPES)}")
        if isinstance(default, tuple):
            default = list(default)
        specs.append(ParameterSpec(name, default, description, typ, bool(options.get("dynamic_typing", False))))
    return specs


def declare_parameters(node, params: Mapping[str, tuple], *, dynamic_typing: bool = False) -> dict:
    """Declare every parameter of `params` on `node` with a descriptor; return ``{name: value}``.

    ``dynamic_typing=True`` lets every parameter take a value of another type than its default's (the
    node then checks the values itself, e.g. an integer where a list of integers is expected).

    The descriptor holds the description (with the unit, where the name carries one) and the type; a
    parameter given with another type than declared is refused by rclpy at start with an error naming it.
    """
    from rcl_interfaces.msg import ParameterDescriptor, ParameterType

    codes = {"bool": ParameterType.PARAMETER_BOOL, "integer": ParameterType.PARAMETER_INTEGER,
             "double": ParameterType.PARAMETER_DOUBLE, "string": ParameterType.PARAMETER_STRING,
             "bool[]": ParameterType.PARAMETER_BOOL_ARRAY, "integer[]": ParameterType.PARAMETER_INTEGER_ARRAY,
             "double[]": ParameterType.PARAMETER_DOUBLE_ARRAY, "string[]": ParameterType.PARAMETER_STRING_ARRAY}
    values = {}
    for spec in parameter_specs(params):
        dynamic = spec.dynamic_typing or dynamic_typing
        desc = ParameterDescriptor(name=spec.name, description=spec.description, dynamic_typing=dynamic)
        if not dynamic:
            desc.type = codes[spec.type]
        unit = spec.unit
        if unit:
            desc.additional_constraints = f"unit: {unit}"
        if isinstance(spec.default, list) and not spec.default:
            # an empty list cannot say its element type to rclpy: declared with dynamic typing (the node
            # checks the elements), documented with the type of the spec
            desc.dynamic_typing = True
            desc.type = 0
        node.declare_parameter(spec.name, spec.default, desc)
        values[spec.name] = node.get_parameter(spec.name).value
    # a parameter given to the node (params file, -p) that it does not have: rclpy ignores it without a
    # word; a typo would then run the node on its default
    unknown = sorted(k for k in getattr(node, "_parameter_overrides", {}) if not node.has_parameter(k))
    if unknown:
        raise ValueError(f"unknown parameter{'s' if len(unknown) > 1 else ''} {', '.join(unknown)} for node "
                         f"{node.get_name()!r}; its parameters: {', '.join(sorted(values))}")
    return values

