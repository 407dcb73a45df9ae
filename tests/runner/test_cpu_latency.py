"""--low-latency: the runner's PM QoS request on the CPUs' wake-up latency (pipeline.cpu_latency)."""
import struct

import pytest

from pipeline.config import build_arg_parser, load_config
from pipeline.cpu_latency import CpuWakeupLatency


def test_the_request_is_written_held_and_released(tmp_path):
    dev = tmp_path / "cpu_dma_latency"  # a plain file stands in for the device: the same open and write
    dev.write_bytes(b"")
    req = CpuWakeupLatency(0, path=str(dev))
    with req:
        assert req.held and "held at 0 us" in req.description and "polled instead of halting" in req.description
        assert struct.unpack("i", dev.read_bytes()) == (0,)
    assert not req.held


def test_a_refused_request_says_why_and_the_run_goes_on(tmp_path):
    req = CpuWakeupLatency(0, path=str(tmp_path / "no_such_device"))
    assert req.acquire() is False and not req.held
    assert "not held" in req.description and "no_such_device" in req.description
    assert "No such file" in req.description
    req.release()  # nothing held: nothing to do
    with pytest.raises(ValueError, match="whole number of microseconds"):
        CpuWakeupLatency(-3)


def test_the_option_and_its_configuration():
    args = build_arg_parser().parse_args(["--low-latency"])
    assert load_config(args)["run"]["cpu_wakeup_latency_us"] == 0
    assert load_config(build_arg_parser().parse_args([]))["run"]["cpu_wakeup_latency_us"] == -1
    with pytest.raises(ValueError, match="run.cpu_wakeup_latency_us"):
        load_config(build_arg_parser().parse_args(["--set", "run.cpu_wakeup_latency_us=fast"]))
