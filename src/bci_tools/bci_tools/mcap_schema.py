"""ROS 2 message definitions in the form MCAP files (and `ros2 bag`, Foxglove) expect. ROS-free.

A schema of encoding `ros2msg` is named by the type's full name, ``pkg/msg/Type`` (as rosbag2 names it, and
as ``ros2 bag`` and the bag readers look types up), and holds the type's .msg text followed, for each nested
type, by a line of 80 '=', a line ``MSG: pkg/Type`` and that type's text (rosbag2's "Message Definition
Encoding"). A nested type is named as the .msg fields reference it, ``pkg/Type`` (``std_msgs/Header``):
Foxglove's parser (``@foxglove/rosmsg``, used by the Foxglove and Lichtblick apps and by the reference
WebSocket client) resolves a field's type by that exact name, and refused ``MSG: std_msgs/msg/Header``
("Expected 1 top level type definition for 'std_msgs/Header'"); ``mcap_ros2``'s decoder reads either.
"""
from __future__ import annotations

import os
import re
from pathlib import Path

PRIMITIVES = {
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32",
    "int64", "uint64", "string", "wstring",
}
_SEPARATOR = "=" * 80


def _share_dirs() -> list[Path]:
    dirs = []
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / "share")
    return dirs


def find_msg_file(type_name: str) -> Path:
    """The .msg file of `pkg/msg/Type` (or `pkg/Type`) found through AMENT_PREFIX_PATH."""
    pkg, _, name = _split(type_name)
    for share in _share_dirs():
        path = share / pkg / "msg" / f"{name}.msg"
        if path.is_file():
            return path
    raise FileNotFoundError(f"no definition of {pkg}/msg/{name} under AMENT_PREFIX_PATH "
                            f"({os.environ.get('AMENT_PREFIX_PATH', '')!r}); is the workspace sourced?")


def _split(type_name: str) -> tuple[str, str, str]:
    parts = type_name.strip("/").split("/")
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    if len(parts) == 2:
        return parts[0], "msg", parts[1]
    raise ValueError(f"message type {type_name!r} is not of the form pkg/msg/Type")


def ros2_type_name(type_name: str) -> str:
    """The full ROS 2 name ``pkg/msg/Type`` of `type_name` (``pkg/msg/Type`` or ``pkg/Type``)."""
    pkg, sub, name = _split(type_name)
    return f"{pkg}/{sub}/{name}"


def _field_types(text: str, own_pkg: str) -> list[str]:
    """Nested (non-primitive) types referenced by the fields of a .msg text, as pkg/msg/Type."""
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        tokens = line.split(None, 1)
        if len(tokens) < 2 or "=" in tokens[1]:
            continue  # blank line, or a constant ("uint8 A = 1"): references no type
        base = re.sub(r"\[.*\]$", "", tokens[0])      # arrays: T[], T[3], T[<=3]
        base = re.sub(r"<=\d+$", "", base)             # bounded strings: string<=10
        if base in PRIMITIVES:
            continue
        if base == "Header":
            out.append("std_msgs/msg/Header")
        elif "/" in base:
            out.append(ros2_type_name(base))
        else:
            out.append(f"{own_pkg}/msg/{base}")
    return out


def message_definition(type_name: str) -> str:
    """The full `ros2msg` schema text of a message type, nested definitions appended once each."""
    pkg, _, name = _split(type_name)
    top = find_msg_file(type_name).read_text()
    seen: set[str] = set()
    parts = [top.rstrip("\n")]
    queue = _field_types(top, pkg)
    while queue:
        dep = queue.pop(0)
        if dep in seen:
            continue
        seen.add(dep)
        text = find_msg_file(dep).read_text()
        dep_pkg, _, dep_name = _split(dep)
        parts.append(f"{_SEPARATOR}\nMSG: {dep_pkg}/{dep_name}\n{text.rstrip(chr(10))}")
        queue.extend(_field_types(text, dep.split("/")[0]))
    return "\n".join(parts) + "\n"
