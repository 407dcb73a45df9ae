"""A restarted node gets what it missed: the source (and, for the copilot, the decoder) publish again, from
their histories, everything from the node's last complete window on, while the source is still held.

The decoder: the EEG (and EMG) from the first sample of the window after the last estimate the monitor
saw (``last + step - window + 1``), so its first window is the next one. The copilot: the estimates after
the last verdict (the decoder's ``~/resend``) and the streams from the first sample of the first of their
windows, so each gets its verdict. The other subscribers already have those frames and skip them
(bci_common.stream_lock). What a history no longer holds is counted (``samples_not_held``).
"""
from __future__ import annotations

import time

__all__ = ["read_windows", "resend_missed"]


def _number(value, default: int) -> int:
    try:
        return int(float(value))
    except (TypeError, ValueError):
        return default


def read_windows(monitor) -> dict:
    """The decoder's and copilot's window and step as they said on /diagnostics (before a restart
    makes the monitor forget what the dead node said)."""
    dec_window = _number(monitor.diagnostics_value("decoder_node", "window"), 0)
    return dict(step=_number(monitor.diagnostics_value("decoder_node", "step"), 0), decoder_window=dec_window,
                copilot_window=_number(monitor.diagnostics_value("copilot_node", "window"), dec_window))


def _call_resend(monitor, service: str, from_sample: int, timeout_s: float = 5.0):
    from bci_interfaces.srv import Resend

    client = monitor.create_client(Resend, service)
    try:
        if not client.wait_for_service(timeout_sec=timeout_s):
            return None
        fut = client.call_async(Resend.Request(from_sample=max(0, int(from_sample))))
        deadline = time.monotonic() + timeout_s
        while not fut.done() and time.monotonic() < deadline:
            time.sleep(0.02)
        return fut.result() if fut.done() else None
    finally:
        monitor.destroy_client(client)


def resend_missed(monitor, name: str, windows: dict, source: str, decoder: str, log) -> str | None:
    """Have the restarted node `name` (decoder or copilot) sent what it missed; returns the line for the
    report (None for a node that needs nothing sent again)."""
    step, w_dec, w_cop = windows["step"], windows["decoder_window"], windows["copilot_window"]
    if name not in ("decoder", "copilot") or step < 1 or w_dec < 1:
        return None
    parts = []
    if name == "decoder":
        last = monitor.last_hand_sample
        first = 0 if last is None else last + step - w_dec + 1
    else:
        last = monitor.last_verdict_sample
        first = 0 if last is None else last + step - max(w_dec, w_cop) + 1
    r = _call_resend(monitor, f"/{source}/resend", first)
    parts.append(f"source: {r.message}" if r is not None else "source: ~/resend not answered")
    lost = 0 if r is None else int(r.samples_not_held)
    if name == "copilot":
        r2 = _call_resend(monitor, f"/{decoder}/resend", 0 if last is None else last + 1)
        parts.append(f"decoder: {r2.message}" if r2 is not None else "decoder: ~/resend not answered")
    line = (f"{name} restarted after window end {last if last is not None else 'none'}: sent again from EEG "
            f"sample {max(0, first)}; " + "; ".join(parts) + (f"; {lost} samples lost (beyond the history)"
                                                              if lost else ""))
    log(line)
    if hasattr(monitor, "recoveries"):
        monitor.recoveries.append(line)
    return line
