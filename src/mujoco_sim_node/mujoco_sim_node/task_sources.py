"""The task evaluator's jobs from its command line: the dataset's lifts and each source's targets (no ROS)."""
from __future__ import annotations

from .task_eval import (SOURCES, EvalSetup, decoder_stream, fit_template, grasp_point_from_lifts, lift_task,
                        parse_lifts, random_drop, recorded_stream, template_stream)
from .task_outcome import TaskThresholds
from .workspace import WorkspaceMap


def _load_decoder(path: str):
    from decoder_node.checkpoint import Decoder

    if not path:
        from decoder_node.default_models import ensure_default_decoder

        path = str(ensure_default_decoder(False))
    return Decoder.load(path) if hasattr(Decoder, "load") else Decoder(path)


def _copilot_streams(a, lifts, decoder, dec_streams):
    """decoder+copilot streams (the copilot's accepted points sent) and the copilot's drop fraction."""
    from copilot_node.copilot_lifts import copilot_lifts_for
    from copilot_node.offline_gating import gate_lift

    from .task_eval import TargetStream

    copilot = _load_copilot(a.copilot, decoder)
    clifts = copilot_lifts_for(a.dataset, a.participant, [L.lift for L in lifts], series=a.series)
    out, dropped, total = [], 0, 0
    for L, cl, s in zip(lifts, clifts, dec_streams):
        g = gate_lift(copilot, cl, pred_m=None, decoder=decoder)
        if len(g) != len(s.arrival_s):
            raise ValueError(f"lift {L.lift}: the copilot gated {len(g)} windows, the decoder gave {len(s.arrival_s)}")
        out.append(TargetStream("decoder+copilot", s.arrival_s, s.refers_s, s.midpoint_m, s.aperture_m,
                                g.accepted.astype(bool)))
        dropped += int((~g.accepted).sum())
        total += len(g)
    return out, dropped / max(1, total)


def _load_copilot(path: str, decoder):
    from copilot_node.copilot_checkpoint import load_copilot

    if not path:
        from copilot_node.default_models import ensure_default_copilot

        path = str(ensure_default_copilot(bool(decoder.uses_emg)))
    return load_copilot(path)


def collect_jobs(a):
    """(EvalSetup, [(LiftTask, TargetStream)], info) for the parsed arguments ``a`` of task_eval's CLI."""
    from bci_data.dataset import WayEegGal

    sources = [s.strip() for s in a.sources.split(",") if s.strip()]
    bad = [s for s in sources if s not in SOURCES]
    if bad or not sources:
        raise ValueError(f"--sources {a.sources!r}: unknown {bad}; expected a comma-separated list of {list(SOURCES)}")
    ds = WayEegGal(a.dataset)
    all_lifts = ds.lifts(a.participant)
    series = ds.lifts(a.participant, a.series)
    wanted = parse_lifts(a.lifts)
    lifts = [L for L in series if L.lift in wanted]
    missing = sorted(set(wanted) - {L.lift for L in lifts})
    if missing:
        raise ValueError(f"participant {a.participant} series {a.series} has no lifts {missing} "
                         f"(it has {[L.lift for L in series]})")
    setup = EvalSetup(WorkspaceMap.fit_lifts(all_lifts), grasp_point_from_lifts(all_lifts), TaskThresholds(),
                      timestep_s=float(a.timestep_s))
    info = {"dataset": str(a.dataset), "participant": a.participant, "series": a.series,
            "evaluated_lifts": [L.lift for L in lifts], "sources": sources}
    streams: dict[str, list] = {}
    if "recorded" in sources:
        streams["recorded"] = [recorded_stream(L) for L in lifts]
    if "template" in sources:
        train = [L for L in series if L.lift not in wanted]
        if len(train) < 3:
            raise ValueError("the template is fitted on the series' other lifts: evaluate fewer lifts (3 or more "
                             "must stay out)")
        tmpl = fit_template(train)
        streams["template"] = [template_stream(tmpl, L) for L in lifts]
        info["template_train_lifts"] = [L.lift for L in train]
    fraction = float(a.drop_fraction)
    base = streams.get("recorded") or [recorded_stream(L) for L in lifts]
    info["random_drops_from"] = "recorded"
    if {"decoder", "decoder+copilot"} & set(sources):
        decoder = _load_decoder(a.decoder)
        dec = [decoder_stream(decoder, L) for L in lifts]
        info["decoder"] = str(getattr(decoder, "model_id", ""))
        if "decoder" in sources:
            streams["decoder"] = dec
        if "decoder+copilot" in sources:
            streams["decoder+copilot"], fraction = _copilot_streams(a, lifts, decoder, dec)
        base, info["random_drops_from"] = dec, "decoder"
    if "random" in sources:
        streams["random"] = [random_drop(s, fraction, a.seed + i) for i, s in enumerate(base)]
        info["random_drop_fraction"] = fraction
    jobs = [(lift_task(L), s[i]) for name in sources for i, L in enumerate(lifts) for s in (streams[name],)]
    return setup, jobs, info
