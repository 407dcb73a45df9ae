"""diagnostic_msgs/DiagnosticArray of a node's counters."""
from __future__ import annotations

from typing import Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

__all__ = ["diagnostic_array"]


def diagnostic_array(node, name: str, values: Mapping[str, object], *, level=DiagnosticStatus.OK,
                     message: str = "ok", hardware_id: str = "") -> DiagnosticArray:
    """A DiagnosticArray with one status named `name` holding `values` as key/value strings."""
    arr = DiagnosticArray()
    arr.header.stamp = node.get_clock().now().to_msg()
    st = DiagnosticStatus()
    # DiagnosticStatus.level is a byte: OK, WARN, ERROR, STALE are b'\x00'..b'\x03'
    st.level = level if isinstance(level, bytes) else bytes([int(level)])
    st.name = name
    st.message = message
    st.hardware_id = hardware_id or name
    st.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()]
    arr.status = [st]
    return arr


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)
