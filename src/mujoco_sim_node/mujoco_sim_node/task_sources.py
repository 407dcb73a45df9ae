"""The task evaluator's jobs from its command line: the dataset's lifts and each source's targets (no ROS).

The decoder-based sources (``decoder``, ``decoder+copilot``, ``random``) share one set of points per lift:
the decoder's predictions for the lift's scheduled windows of the filtered series (the copilot's lifts,
``copilot_node.copilot_lifts``, filtered with the decoder's own filter settings), through the copilot's
offline gating core when the copilot runs (``copilot_node.offline_gating.gate_lift``, the machine driven
by the participant's recorded sensors), so that the three differ only in which points move the arm.
"""
from __future__ import annotations

import math

import numpy as np

from .task_eval import (SOURCES, EvalSetup, TargetStream, fit_template, grasp_point_from_lifts, lift_task,
                        parse_lifts, random_drop, recorded_stream, template_stream)
from .task_outcome import TaskThresholds
from .workspace import WorkspaceMap


def _decoder(path: str):
    from bci_learning.checkpoint import load_decoder

    if not path:
        from bci_learning.default_models import ensure_default_decoder

        path = str(ensure_default_decoder(False))
    return load_decoder(path)


def _copilot(path: str, decoder, sensor_mode: str = "none"):
    from copilot_node.copilot_checkpoint import load_copilot

    if not path:
        from copilot_node.default_models import ensure_default_copilot

        path = str(ensure_default_copilot(bool(decoder.uses_emg), sensor_mode=sensor_mode))
    copilot = load_copilot(path)
    copilot.check_decoder(decoder.model_id)
    return copilot


def decoder_split_keys(decoder, part: str) -> list[tuple]:
    """The (participant, series, lift) keys of the decoder's training split ``part`` ('train', 'val', 'test')."""
    from bci_data.split import Split

    split = Split.from_dict(decoder.meta["training"]["split"])
    return [tuple(int(v) for v in k) for k in getattr(split, part)]


def _stream_of(name: str, clift, last_rows, pred_m, delay: int, rate: float, sent=None) -> TargetStream:
    """A decoder's points of one copilot lift as a TargetStream in window time."""
    t = np.asarray(clift.record.eeg_t_s, float)
    last = np.asarray(last_rows, np.int64)
    arrival = t[last]
    pred = np.asarray(pred_m, float)
    return TargetStream(name, arrival, arrival + delay / rate, 0.5 * (pred[:, :3] + pred[:, 3:]),
                        np.linalg.norm(pred[:, :3] - pred[:, 3:], axis=1), sent)


def _robot_gate_stream(copilot, cl, g, delay: int, rate: float) -> TargetStream:
    """The decoder+copilot(robot) stream of one lift: the points of ``g`` (its offline gating), gated in
    lockstep by a RobotTouchGate."""
    from copilot_node.copilot import MODES
    from copilot_node.offline_gating import lift_windows

    from .touch_gate import RobotTouchGate, gate_tables

    ws = lift_windows(cl, copilot.window, copilot.delay_samples, copilot.step)
    if not np.array_equal(ws.last_sample, g.last_sample):
        raise ValueError(f"lift {cl.key}: the copilot's windows differ from its gating's")
    accept = gate_tables(copilot, ws.eeg, ws.emg if copilot.uses_emg else None, g.pred_m, g.probabilities)
    gate = RobotTouchGate(copilot.graph, rate, np.asarray(g.last_sample), g.probabilities, accept, tuple(MODES),
                          list(cl.events))
    st = _stream_of("decoder+copilot(robot)", cl, g.last_sample, g.pred_m, delay, rate)
    st.gate, st.touch_first_s = gate, float(np.asarray(cl.record.eeg_t_s)[0])
    return st


#: The copilot sources and the sensor mode of each one's copilot (copilot_node.sensor_modes).
COPILOT_SOURCES = {"decoder+copilot": "none", "decoder+copilot(recorded)": "recorded",
                   "decoder+copilot(robot)": "robot"}


def decoder_streams(a, keys, sources) -> tuple[dict, dict]:
    """The decoder's streams for ``keys`` and, for each copilot source in `sources`
    (:data:`COPILOT_SOURCES`), the points its copilot accepts: ``decoder+copilot`` the EEG-only copilot
    (the default), ``decoder+copilot(recorded)`` the machine driven by the participant's recorded grasp,
    ``decoder+copilot(robot)`` the machine fed the simulated touch in lockstep. Returns (streams, what
    was used)."""
    from bci_data.preprocessing import FilterSettings
    from copilot_node.copilot_lifts import load_copilot_lifts
    from copilot_node.offline_gating import lift_windows

    decoder = _decoder(a.decoder)
    settings = FilterSettings.from_dict((decoder.meta.get("filters") or {}).get("settings"))
    clifts = {cl.key: cl for cl in load_copilot_lifts(a.dataset, [a.participant], keys=keys,
                                                       use_emg=decoder.uses_emg, settings=settings, progress=False)}
    rate, delay = decoder.eeg_rate_hz, decoder.delay_samples
    out: dict = {"decoder": []}
    for k in keys:
        cl = clifts[k]
        ws = lift_windows(cl, decoder.window, delay, decoder.step)
        out["decoder"].append(_stream_of("decoder", cl, ws.last_sample, decoder.predict_m(ws.eeg, ws.emg), delay, rate))
    info = {"decoder": decoder.model_id}
    for name, mode in COPILOT_SOURCES.items():
        if name in sources:
            out[name], info[f"{name} drop fraction"] = _copilot_streams(name, mode, a, keys, clifts, decoder)
    if "decoder+copilot" in sources:
        info["copilot_drop_fraction"] = info["decoder+copilot drop fraction"]
        info["copilot_sensors"] = "none (EEG only: classifier and critic)"
    return out, info


def _copilot_streams(name: str, mode: str, a, keys, clifts, decoder) -> tuple[list, float]:
    """One copilot source's streams (the points its copilot of sensor mode `mode` accepts) and the
    fraction of points it dropped offline."""
    from copilot_node.offline_gating import gate_lift

    copilot = _copilot(a.copilot if mode == "none" else "", decoder, mode)
    rate, delay = decoder.eeg_rate_hz, decoder.delay_samples
    streams, dropped, total = [], 0, 0
    for k in keys:
        cl = clifts[k]
        g = gate_lift(copilot, cl, decoder=decoder)
        dropped, total = dropped + int((~g.accepted).sum()), total + len(g)
        streams.append(_robot_gate_stream(copilot, cl, g, delay, rate) if mode == "robot" else
                       _stream_of(name, cl, g.last_sample, g.pred_m, delay, rate, g.accepted.astype(bool)))
    return streams, dropped / max(1, total)


def _evaluated_keys(a, ds_lifts):
    """The lifts evaluated: '--lifts test' (the decoder's test split) or numbers of the series."""
    if str(a.lifts).strip() == "test":
        keys = [k for k in decoder_split_keys(_decoder(a.decoder), "test") if k[0] == a.participant]
        if not keys:
            raise ValueError(f"the decoder's test split has no lift of participant {a.participant}")
        return keys
    return [(a.participant, a.series, n) for n in parse_lifts(a.lifts)]


def collect_jobs(a):
    """(EvalSetup, [(LiftTask, TargetStream)], info) for the parsed arguments ``a`` of task_eval's CLI."""
    from bci_data.dataset import WayEegGal

    sources = [s.strip() for s in a.sources.split(",") if s.strip()]
    bad = [s for s in sources if s not in SOURCES]
    if bad or not sources:
        raise ValueError(f"--sources {a.sources!r}: unknown {bad}; expected a comma-separated list of {list(SOURCES)}")
    ds = WayEegGal(a.dataset)
    all_lifts = ds.lifts(a.participant)
    by_key = {(L.participant, L.series, L.lift): L for L in all_lifts}
    keys = _evaluated_keys(a, all_lifts)
    missing = [k for k in keys if k not in by_key]
    if missing:
        raise ValueError(f"the dataset has no lifts {missing} (participant {a.participant} has "
                         f"{len(all_lifts)} lifts in series {sorted({L.series for L in all_lifts})})")
    lifts = [by_key[k] for k in keys]
    setup = EvalSetup(WorkspaceMap.fit_lifts(all_lifts), grasp_point_from_lifts(all_lifts), TaskThresholds(),
                      timestep_s=float(a.timestep_s))
    info = {"dataset": str(a.dataset), "participant": a.participant,
            "evaluated_lifts": ["-".join(map(str, k)) for k in keys], "sources": sources}
    streams: dict[str, list] = {}
    if "recorded" in sources:
        streams["recorded"] = [recorded_stream(L) for L in lifts]
    if "template" in sources:
        if str(a.lifts).strip() == "test":  # the decoder's own training lifts
            train_keys = set(decoder_split_keys(_decoder(a.decoder), "train"))
        else:
            train_keys = {k for k in by_key if k[1] == a.series} - set(keys)
        train = [by_key[k] for k in sorted(train_keys) if k in by_key]
        if len(train) < 3:
            raise ValueError("the template needs 3 or more training lifts outside the evaluated ones")
        tmpl = fit_template(train)
        streams["template"] = [template_stream(tmpl, L) for L in lifts]
        info["template_train_lifts"] = len(train)
    base = streams.get("recorded") or [recorded_stream(L) for L in lifts]
    fraction, info["random_drops_from"] = float(a.drop_fraction), "recorded"
    if ({"decoder"} | set(COPILOT_SOURCES)) & set(sources):
        dec, dinfo = decoder_streams(a, keys, sources)
        info.update(dinfo)
        streams.update({k: v for k, v in dec.items() if k in sources})
        base, info["random_drops_from"] = dec["decoder"], "decoder"
        fraction = info.get("copilot_drop_fraction", fraction)
    if "random" in sources:
        if not math.isfinite(fraction):
            raise ValueError(f"drop fraction {fraction} is not a number")
        streams["random"] = [random_drop(s, fraction, a.seed + i) for i, s in enumerate(base)]
        info["random_drop_fraction"] = fraction
    jobs = [(lift_task(L), streams[name][i]) for name in sources for i, L in enumerate(lifts)]
    return setup, jobs, info
