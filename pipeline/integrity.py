"""The run report's stream-integrity section: what every subscriber refused, who else published, what a
restarted node was sent again, and whether the counts fit what the wall time allows.

Every node of the data path and the runner's monitor lock each stream to one source and check every
message before it touches their state (bci_common.stream_lock); their counters come on /diagnostics as
``<stream>_refused``, ``<stream>_refused_by_reason`` and ``<stream>_foreign_sources``.
"""
from __future__ import annotations


__all__ = ["integrity_section", "format_integrity", "samples_bound"]

_KEYS = ("_refused_by_reason", "_foreign_sources", "_source_restarts", "_resent_skipped")


def _gate_values(values: dict) -> dict:
    """{stream: {what: value}} of one node's gate counters (the keys bci_common.stream_lock publishes)."""
    out: dict = {}
    for k, v in values.items():
        for suffix in _KEYS:
            if k.endswith(suffix) and v not in ("", "0", 0, None):
                out.setdefault(k[:-len(suffix)], {})[suffix.lstrip("_")] = v
    return out


def samples_bound(wall_s: float, rate_hz: float, speed: float) -> int | None:
    """The most samples of a `rate_hz` stream a run of `wall_s` can have carried at `speed` (None: as fast as
    possible, no bound), with one second of slack."""
    if not speed or speed <= 0:
        return None
    return int((wall_s + 1.0) * rate_hz * speed)


def integrity_section(rec, monitor_refusals: dict | None, recoveries: list, *, wall_s: float,
                      speed: float, eeg_rate_hz: float = 500.0) -> dict:
    """The report's ``stream_integrity``: per node and stream, refusals by reason and foreign sources
    named; the restarted nodes' resends; the EEG count against the wall time's bound."""
    nodes = {}
    for status, values in sorted(rec.diagnostics.items()):
        g = _gate_values(values)
        if g:
            nodes[status] = g
    if monitor_refusals:
        g = _gate_values(monitor_refusals)
        if monitor_refusals.get("targets_refused"):
            g.setdefault("target", {})["refused_by_reason"] = f"invalid={monitor_refusals['targets_refused']}"
        if g:
            nodes["pipeline_monitor"] = g
    bound = samples_bound(wall_s, eeg_rate_hz, speed)
    return dict(nodes=nodes, recoveries=list(recoveries), eeg_samples_bound=bound,
                eeg_samples_within_bound=bound is None or rec.eeg_samples <= bound)


def format_integrity(section: dict | None) -> list[str]:
    """The section's lines (none when nothing was refused, resent or out of bounds)."""
    if not section:
        return []
    lines = []
    for node, streams in section["nodes"].items():
        for stream, what in streams.items():
            parts = []
            if what.get("refused_by_reason"):
                parts.append(f"refused {what['refused_by_reason']}")
            if what.get("resent_skipped"):
                parts.append(f"{what['resent_skipped']} resent frames skipped (already had)")
            if what.get("source_restarts"):
                parts.append(f"source restarted {what['source_restarts']} times")
            if parts:
                lines.append(f"    {node} {stream}: " + "; ".join(parts))
            if what.get("foreign_sources"):
                lines.append(f"    ERROR {node} {stream}: a second source published: {what['foreign_sources']}")
    for r in section["recoveries"]:
        lines.append(f"    recovery: {r}")
    if not section["eeg_samples_within_bound"]:
        lines.append(f"    ERROR: the monitor counted more EEG samples than the wall time allows "
                     f"({section['eeg_samples_bound']}); the counts are not to be trusted")
    if not lines:
        return []
    if len(lines) > 12:
        lines = lines[:12] + [f"    ... and {len(lines) - 12} more lines (report.json: stream_integrity)"]
    return ["stream integrity (one source per stream; messages checked before use):"] + lines

