"""Hold the CPUs out of their idle states while the graph runs: a PM QoS request on /dev/cpu_dma_latency.

Linux keeps a request on the CPUs' wake-up latency for as long as a process holds /dev/cpu_dma_latency
open with a 32-bit latency (us) written to it; at 0 the idle governor polls instead of halting (on a VM
the guest's haltpoll then never hands the virtual CPU back to the host), so a message wakes its node
without the CPU's way back from an idle state. The real-time guides of ROS 2 and of audio and control
rigs ask for the same (tuned's latency-performance profile, cyclictest). The cost: the CPUs never idle,
which a laptop pays in power and heat, so it is off unless asked for (``--low-latency``). The request
ends when the file is closed, or when the process holding it ends, however it ends.
"""
from __future__ import annotations

import os
import struct

__all__ = ["CpuWakeupLatency", "DEVICE"]

DEVICE = "/dev/cpu_dma_latency"


class CpuWakeupLatency:
    """A PM QoS request of ``latency_us`` on every CPU's wake-up latency, held between :meth:`acquire` and
    :meth:`release` (or the ``with`` block).

    Parameters
    ----------
    latency_us : int
        The wake-up latency asked for, us (0: poll, never halt).
    path : str
        The PM QoS device.
    """

    def __init__(self, latency_us: int = 0, path: str = DEVICE):
        if not isinstance(latency_us, int) or isinstance(latency_us, bool) or latency_us < 0:
            raise ValueError(f"latency_us is {latency_us!r}; expected a whole number of microseconds >= 0")
        self.latency_us = latency_us
        self.path = path
        self._fd: int | None = None
        self.description = "not requested"

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> bool:
        """Open the device and write the request; False (and :attr:`description` says why) where the
        system refuses it (no such device, no permission): the run goes on with the CPUs as they are."""
        if self._fd is not None:
            return True
        try:
            fd = os.open(self.path, os.O_WRONLY)
        except OSError as e:
            self.description = (f"not held: {self.path}: {e.strerror} (it needs write access to the device, e.g. "
                                "root; the CPUs' idle states are as the system sets them)")
            return False
        try:
            os.write(fd, struct.pack("i", self.latency_us))
        except OSError as e:
            os.close(fd)
            self.description = f"not held: writing {self.latency_us} us to {self.path}: {e.strerror}"
            return False
        self._fd = fd
        self.description = (f"held at {self.latency_us} us ({self.path}) while the graph ran: the CPUs "
                            + ("polled instead of halting" if self.latency_us == 0 else
                               f"stayed out of idle states slower than {self.latency_us} us to leave"))
        return True

    def release(self) -> None:
        """End the request (closing the device is what ends it)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> "CpuWakeupLatency":
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()
