"""Parameter declaration with descriptors, for every node of the graph.

A node lists its parameters once, as a mapping ``name -> (default, description)`` (or
``(default, description, options)``), and calls :func:`declare_parameters`: each parameter is declared
with a ``ParameterDescriptor`` holding its description, type and range, so ``ros2 param describe`` tells
a user what it means and what it may be, and the READMEs' parameter tables are generated from the same
mapping (:mod:`bci_common.paramdoc`). A description starts with the unit where the value has one
(``"s between /diagnostics messages"``). Options:

- ``"type"``: the ROS type name where the default cannot say it (``"integer[]"`` for an empty list);
- ``"dynamic_typing"``: the value may be of another type than the default's;
- ``"range"``: ``(low, high)``, both inclusive, ``None`` for no bound on that side; for a number, or for
  every element of a list of numbers. Declared as the descriptor's integer or floating-point range
  (which rclpy enforces, also on a later ``ros2 param set``) where both bounds are given;
- ``"positive"``: ``True`` for a number that must be above 0 (a rate, a period), which an inclusive
  range cannot say;
- ``"choices"``: the values a string (or every element of a list of strings) may take.

A floating-point value must also be finite. :func:`check_value` applies the same rules without ROS, so
the runner checks a whole configuration before it starts a process, and a node's own checks are the
declaration's.

The spec helpers (:func:`parameter_specs`, :func:`unit_of`) are ROS-free; :func:`declare_parameters` needs rclpy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

__all__ = ["ParameterSpec", "parameter_specs", "declare_parameters", "type_name_of", "unit_of", "check_value",
           "check_values", "check_fields", "coerce_value"]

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
    range: tuple | None = None
    positive: bool = False
    choices: tuple | None = None

    @property
    def unit(self) -> str:
        return unit_of(self.name)

    @property
    def allowed(self) -> str:
        """What the value may be, in words (``"1 to 250"``, ``"> 0"``, ``"one of: a, b"``), or ''."""
        parts = []
        if self.choices:
            parts.append("one of: " + ", ".join(map(str, self.choices)))
        lo, hi = self.range or (None, None)
        if self.positive:
            parts.append(f"> 0 to {hi:g}" if hi is not None else "> 0")
        elif lo is not None and hi is not None:
            parts.append(f"{lo:g} to {hi:g}")
        elif lo is not None:
            parts.append(f">= {lo:g}")
        elif hi is not None:
            parts.append(f"<= {hi:g}")
        return "; ".join(parts)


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
        unknown = set(options) - set(_OPTIONS)
        if unknown:
            raise ValueError(f"parameter {name!r}: unknown options {sorted(unknown)}; allowed: {', '.join(_OPTIONS)}")
        try:
            typ = options.get("type") or type_name_of(default)
        except ValueError as e:
            raise ValueError(f"parameter {name!r}: {e}") from e
        if typ not in _TYPES:
            raise ValueError(f"parameter {name!r}: type {typ!r} is not one of {list(_TYPES)}")
        if isinstance(default, tuple):
            default = list(default)
        spec = ParameterSpec(name, default, description, typ, bool(options.get("dynamic_typing", False)),
                             _range_option(name, options.get("range")), bool(options.get("positive", False)),
                             tuple(options["choices"]) if options.get("choices") else None)
        try:
            check_value(spec, default)
        except ValueError as e:
            raise ValueError(f"the default of {e}") from None
        specs.append(spec)
    return specs


_OPTIONS = ("type", "dynamic_typing", "range", "positive", "choices")


def _range_option(name: str, rng) -> tuple | None:
    if rng is None:
        return None
    if not isinstance(rng, (tuple, list)) or len(rng) != 2 or not all(v is None or isinstance(v, (int, float))
                                                                       for v in rng):
        raise ValueError(f"parameter {name!r}: range must be (low, high) with numbers or None, got {rng!r}")
    if None not in rng and rng[0] > rng[1]:
        raise ValueError(f"parameter {name!r}: range {tuple(rng)} has its low bound above its high bound")
    return tuple(rng)


def _elements(value) -> Sequence:
    return list(value) if isinstance(value, (list, tuple)) else [value]


def check_value(spec: ParameterSpec, value) -> None:
    """Raise ValueError, naming the parameter, the value and what it may be, when `value` breaks `spec`'s
    range, sign or choices, or is a non-finite number. Types are rclpy's to check (and the caller's)."""
    for v in _elements(value):
        if isinstance(v, bool) or not isinstance(v, (int, float, str)):
            continue
        if isinstance(v, str):
            if spec.choices and v not in spec.choices:
                raise ValueError(f"parameter {spec.name!r}: {v!r} is not one of {', '.join(map(repr, spec.choices))}")
            continue
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError(f"parameter {spec.name!r}: {v!r} is not a finite number")
        lo, hi = spec.range or (None, None)
        if (spec.positive and v <= 0) or (lo is not None and v < lo) or (hi is not None and v > hi):
            raise ValueError(f"parameter {spec.name!r}: {v!r} is out of its range ({spec.allowed})")


def _coerce_one(spec: ParameterSpec, kind: str, v):
    if kind == "bool":
        if not isinstance(v, bool):
            raise ValueError(f"parameter {spec.name!r} must be true or false, got {v!r}")
        return v
    if kind == "string":
        return str(v)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        what = "an integer" if kind == "integer" else "a number"
        raise ValueError(f"parameter {spec.name!r} must be {what}, got {v!r}")
    if kind == "integer":
        if int(v) != v:
            raise ValueError(f"parameter {spec.name!r} must be an integer, got {v!r}")
        return int(v)
    return float(v)


def coerce_value(spec: ParameterSpec, value):
    """A value given to a parameter declared with dynamic typing, as its spec's type: an integer-valued
    double for an integer, an integer for a double, one integer for a list of integers; ValueError naming
    the parameter and what it must be otherwise."""
    if spec.type.endswith("[]"):
        kind = spec.type[:-2]
        if not isinstance(value, (list, tuple)):
            if isinstance(value, (str, bytes)) or value is None:
                raise ValueError(f"parameter {spec.name!r} must be {'an integer' if kind == 'integer' else 'a value'} "
                                 f"or a list of them, got {value!r}")
            value = [value]
        return [_coerce_one(spec, kind, v) for v in value]
    return _coerce_one(spec, spec.type, value)


def check_fields(obj, *, positive: Sequence[str] = (), non_negative: Sequence[str] = (),
                 at_least_one: Sequence[str] = ()) -> None:
    """The same rules for the fields of a configuration object (a dataclass of a ROS-free core): raise
    ValueError naming ``Type.field``, its value and what it may be, for a field of `positive` that is not a
    finite number > 0, of `non_negative` not a finite number >= 0, of `at_least_one` not an integer >= 1."""
    kind = type(obj).__name__
    rules = ([(n, ParameterSpec(n, 1.0, "", "double", positive=True)) for n in positive]
             + [(n, ParameterSpec(n, 0.0, "", "double", range=(0, None))) for n in non_negative]
             + [(n, ParameterSpec(n, 1, "", "integer", range=(1, None))) for n in at_least_one])
    for name, spec in rules:
        value = getattr(obj, name)
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            try:
                value = float(value)  # numpy scalars
            except (TypeError, ValueError):
                raise ValueError(f"{kind}.{name} must be a number, got {value!r}") from None
        try:
            check_value(spec, value)
        except ValueError as e:
            raise ValueError(f"{kind}.{str(e).removeprefix('parameter ').replace(repr(name), name, 1)}") from None


def check_values(params: Mapping[str, tuple], values: Mapping[str, object], node: str = "") -> None:
    """:func:`check_value` for each of `values` against `params` (a node's mapping); a name the node does not
    have is refused too, with the names it has."""
    specs = {s.name: s for s in parameter_specs(params)}
    unknown = sorted(set(values) - set(specs))
    who = f" for node {node!r}" if node else ""
    if unknown:
        raise ValueError(f"unknown parameter{'s' if len(unknown) > 1 else ''} {', '.join(unknown)}{who}; its "
                         f"parameters: {', '.join(sorted(specs))}")
    for name, value in values.items():
        try:
            check_value(specs[name], value)
        except ValueError as e:
            raise ValueError(f"{e}{who}") from None


def declare_parameters(node, params: Mapping[str, tuple], *, dynamic_typing: bool = False) -> dict:
    """Declare every parameter of `params` on `node` with a descriptor; return ``{name: value}``.

    ``dynamic_typing=True`` lets every parameter take a value of another type than its default's (the
    node then checks the values itself, e.g. an integer where a list of integers is expected).

    The descriptor holds the description (with the unit, where the name carries one) and the type; a
    parameter given with another type than declared is refused by rclpy at start with an error naming it.
    """
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType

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
        constraints = [f"unit: {spec.unit}"] if spec.unit else []
        if spec.allowed:
            constraints.append(spec.allowed)
        desc.additional_constraints = "; ".join(constraints)
        if spec.range and None not in spec.range and spec.type == "integer":
            desc.integer_range = [IntegerRange(from_value=int(spec.range[0]), to_value=int(spec.range[1]), step=0)]
        elif spec.range and None not in spec.range and spec.type == "double":
            desc.floating_point_range = [FloatingPointRange(from_value=float(spec.range[0]),
                                                            to_value=float(spec.range[1]), step=0.0)]
        if isinstance(spec.default, list) and not spec.default:
            # an empty list cannot say its element type to rclpy: declared with dynamic typing (the node
            # checks the elements), documented with the type of the spec
            desc.dynamic_typing = True
            desc.type = 0
        try:
            node.declare_parameter(spec.name, spec.default, desc)
        except Exception as e:  # rclpy's InvalidParameterValueException: a given value outside the range
            if type(e).__name__ != "InvalidParameterValueException":
                raise
            raise ValueError(f"parameter {spec.name!r} of node {node.get_name()!r}: out of its range "
                             f"({spec.allowed}): {e}") from None
        values[spec.name] = node.get_parameter(spec.name).value
        if dynamic and values[spec.name] is not None:  # the type the spec says, or a ValueError saying so
            values[spec.name] = coerce_value(spec, values[spec.name])
        try:
            check_value(spec, values[spec.name])
        except ValueError as e:
            raise ValueError(f"{e} for node {node.get_name()!r}") from None
    # a parameter given to the node (params file, -p) that it does not have: rclpy ignores it without a
    # word; a typo would then run the node on its default
    unknown = sorted(k for k in getattr(node, "_parameter_overrides", {}) if not node.has_parameter(k))
    if unknown:
        raise ValueError(f"unknown parameter{'s' if len(unknown) > 1 else ''} {', '.join(unknown)} for node "
                         f"{node.get_name()!r}; its parameters: {', '.join(sorted(values))}")
    return values

