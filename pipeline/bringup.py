"""A graph that cannot come up says so at once: which node waits for which topic, and what to do.

Before anything starts, :func:`unpublished_inputs` finds the inputs no node of the configured graph will
publish (a copilot in sensor mode recorded beside a live LSL source without a sensor stream; a decoder
fusing EMG beside an LSL source without an EMG outlet): the run is refused (exit 2) with the line. While
the graph comes up, :func:`waiting_lines` names every subscription of the graph's nodes that has no
publisher yet, so a start-up that hangs says on the console what it waits for, not only in the report.
"""
from __future__ import annotations

__all__ = ["unpublished_inputs", "waiting_lines"]


def unpublished_inputs(cfg: dict) -> list[str]:
    """What the configured graph's nodes subscribe to and no node of it will publish, one line each
    (node, topic, what to do); [] when every input has a publisher."""
    s, out = cfg["source"], []
    if s["kind"] != "lsl":
        return out
    ros = s.get("ros_params") or {}
    if cfg["copilot"]["enabled"] and cfg["copilot"]["sensors"] == "recorded" \
            and not (ros.get("sensors_stream_name") or ros.get("sensors_stream_type")):
        out.append("the copilot (copilot.sensors recorded) reads sensors/grasp, which the LSL source does not "
                   "publish without a sensor outlet: pass --set copilot.sensors=none (EEG alone, the default) or "
                   "give the LSL source a sensor stream (--set source.ros_params.sensors_stream_type=...)")
    if cfg["decoder"]["use_emg"] and not (s.get("lsl_emg_name") or s.get("lsl_emg_type")):
        out.append("the decoder (--emg) reads emg/raw, which the LSL source publishes only from an EMG outlet: "
                   "pass --set source.lsl_emg_type=EMG (or source.lsl_emg_name=NAME), or --eeg-only")
    return out


def waiting_lines(monitor, want_subs: dict, names: dict) -> list[str]:
    """For each topic the graph's nodes wait on that nothing publishes yet: 'NODE waits for TOPIC, which
    nothing publishes' (node names as the runner starts them)."""
    lines = []
    for topic, nodes in sorted(want_subs.items()):
        if monitor.count_publishers(topic) == 0:
            waiting = sorted(n for n in nodes if n != "pipeline_monitor") or ["the monitor"]
            publisher = {"/eeg/raw": names.get("source"), "/decoder/hand": names.get("decoder"),
                         "/copilot/target": names.get("copilot"), "/copilot/verdict": names.get("copilot"),
                         "/decoder/midpoint": names.get("decoder")}.get(topic)
            lines.append(f"{', '.join(waiting)} wait(s) for {topic}, which nothing publishes yet"
                         + (f" (its publisher is {publisher}: is it up?)" if publisher else ""))
    return lines
