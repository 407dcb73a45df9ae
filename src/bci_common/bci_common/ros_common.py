"""ROS glue shared by every node of the graph, in one import.

The pieces live in their own modules: :mod:`bci_common.qos` (QoS profiles), :mod:`bci_common.conversion`
(Time and NeuroFrame conversion), :mod:`bci_common.diagnostics`, :mod:`bci_common.node` (``run_node``, the
node main), :mod:`bci_common.parameters` (declaration with descriptors) and :mod:`bci_common.graph` (the
graph's constants, ROS-free). This module imports rclpy; the ROS-free cores of the packages never import it.
"""
from __future__ import annotations

from .conversion import (array_to_neuroframe, neuroframe_to_array, ns_to_time_msg, time_msg_to_ns,  # noqa: F401
                         wall_time_msg)
from .diagnostics import diagnostic_array  # noqa: F401
from .node import run_node, wait_for_subscribers  # noqa: F401
from .parameters import declare_parameters  # noqa: F401
from .qos import CLOCK_QOS, EVENT_QOS, RESULT_QOS, RESULT_SUB_QOS, SIGNAL_PUB_QOS, SIGNAL_QOS, STATE_QOS  # noqa: F401
