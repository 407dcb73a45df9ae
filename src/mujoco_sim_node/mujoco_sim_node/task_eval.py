"""Offline task evaluator: target sources driven through the simulator with physics, lift by lift (no ROS).

For each lift a target source gives a stream of (arrival time, the time it refers to, index-thumb
midpoint, aperture) in the lift's window time; :func:`simulate_lift` runs the simulator core
(:class:`~mujoco_sim_node.simulation.PandaSimulation`) with physics in lockstep over it, as the node
does on the replay's clock (targets planned when they arrive, stamped with the time they refer to; the
gripper following the aperture; the object put back home at the LED cue unless the fingers touch it),
and scores the lift with a :class:`~mujoco_sim_node.task_outcome.LiftMonitor`. Lifts run in parallel
(:func:`evaluate_lifts`: a process pool; each call is also what one Ray grid cell can run).

Sources (:func:`build_streams`):

- ``recorded``: the participant's own hand, every ``step`` samples, arriving ``delay`` samples ahead of
  the time it refers to, as the decoder's points do: the ceiling of what the mapping, IK and gripper allow;
- ``template``: the cue-locked timing template (``bci_learning.timing_baselines.CueLockedTemplate``: the
  training lifts' mean hand against time since LED-on) on the same schedule;
- ``decoder``: a decoder checkpoint's points for the lift's scheduled windows of the filtered series
  (``mujoco_sim_node.task_sources``: as the copilot's evaluation cuts them);
- ``decoder+copilot``: only the points the EEG-only copilot (the default, sensor mode ``none``) accepts move
  the arm (its offline gating core, ``copilot_node.offline_gating.gate_lift``); the aperture follows
  every point;
- ``decoder+copilot(recorded)``: the same with the copilot whose machine the participant's recorded grasp
  drives (the paper's setting: it is told the true motion phase);
- ``decoder+copilot(robot)``: the loop closed through the robot: the robot-touch copilot's state machine
  fed the simulated touch in lockstep (``mujoco_sim_node.touch_gate``), its decisions moving the arm;
- ``random``: the decoder's points with the same fraction dropped at random (``--drop-fraction`` when no
  copilot ran).

CLI::

    python -m mujoco_sim_node.task_eval --dataset DIR --participant 1 --series 1 --lifts 1-6 \\
        --sources recorded,template,random --out runs/task_eval
    python -m mujoco_sim_node.task_eval --dataset ~/.cache/bci_copilot/standin --lifts test \\
        --sources "recorded,template,decoder,decoder+copilot,decoder+copilot(recorded),decoder+copilot(robot),random" \\
        --out runs/task_eval
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from .scene import SceneConfig
from .simulation import PandaSimulation, SimConfig
from .task_outcome import (OUTCOMES, LiftMonitor, LiftOutcome, TaskThresholds, format_lift_rows,
                           format_rates_table, outcome_rates)
from .workspace import WorkspaceMap

SOURCES = ("recorded", "template", "decoder", "decoder+copilot", "decoder+copilot(recorded)", "decoder+copilot(robot)",
           "random")


@dataclass
class TargetStream:
    """One lift's targets from one source, in the lift's window time (s).

    Attributes
    ----------
    name : str
    arrival_s : (n,) when each point reaches the arm;  refers_s : (n,) the time it refers to (its stamp)
    midpoint_m : (n, 3) index-thumb midpoint, way_eeg_gal, m;  aperture_m : (n,) index-thumb distance, m
    delivered : (n,) bool: the point is sent as a target (the aperture follows every point, as
        /decoder/hand carries every decoded point whatever the copilot says)
    """

    name: str
    arrival_s: np.ndarray
    refers_s: np.ndarray
    midpoint_m: np.ndarray
    aperture_m: np.ndarray
    delivered: np.ndarray | None = None
    gate: object = None  # decides in lockstep which points are sent (touch_gate.RobotTouchGate), else delivered
    touch_first_s: float = 0.0  # with a gate: window time of the gate's row 0 (its touch sample 0)

    def __post_init__(self):
        n = len(self.arrival_s)
        if self.delivered is None:
            self.delivered = np.ones(n, bool)
        for name in ("refers_s", "midpoint_m", "aperture_m", "delivered"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"TargetStream {self.name!r}: {name} has {len(getattr(self, name))} rows, "
                                 f"expected {n} (one per point)")


@dataclass
class LiftTask:
    """What the simulator needs of one lift: its key, window length and LED-on (s of window time), and the
    participant's recorded events (``LiftEvents.as_dict()``, window time)."""

    key: tuple
    duration_s: float
    led_on_s: float
    events: dict = field(default_factory=dict)


@dataclass
class EvalSetup:
    """The simulated scene and scoring shared by every lift (picklable: sent to the worker processes).

    Attributes
    ----------
    map : WorkspaceMap
    grasp_point_m : (3,) where the object is grasped, way_eeg_gal, m (:func:`grasp_point_from_lifts`)
    thresholds : TaskThresholds
    timestep_s : float  physics step, s;  control_period_s : float  the node's control tick, s
    """

    map: WorkspaceMap
    grasp_point_m: np.ndarray
    thresholds: TaskThresholds = field(default_factory=TaskThresholds)
    timestep_s: float = 0.001
    control_period_s: float = 0.01

    def sim_config(self) -> SimConfig:
        grasp, _ = self.map.apply(np.asarray(self.grasp_point_m, float))
        return SimConfig(scene=SceneConfig(timestep_s=self.timestep_s, box_min_m=tuple(self.map.box_min_m),
                                           box_max_m=tuple(self.map.box_max_m), object_position_m=tuple(grasp)))


def grasp_point_from_lifts(lifts: Sequence) -> np.ndarray:
    """Where the object is grasped (way_eeg_gal, m): the mean index-thumb midpoint at first digit touch over
    ``lifts`` (``bci_data.dataset.Lift``), as the node takes it from its map's lifts."""
    pts = []
    for L in lifts:
        t = float(L.events.first_digit_touch_s)
        if math.isfinite(t):
            i = int(np.clip(round(t * L.eeg_rate_hz), 0, L.n_samples - 1))
            pts.append(L.midpoint_m[i])
    if not pts:
        raise ValueError("no lift has a first digit touch time: cannot place the object")
    return np.mean(pts, axis=0)


def object_reset_due(sim: PandaSimulation) -> bool:
    """The object may be put back home: neither finger touches it."""
    s = sim.touch.read(sim.data)
    return s.left_contact_n <= 0.0 and s.right_contact_n <= 0.0


# ---------------------------------------------------------------------------------------------------
# One lift
# ---------------------------------------------------------------------------------------------------
def simulate_lift(setup: EvalSetup, task: LiftTask, stream: TargetStream, *, touch_out: list | None = None,
                  touch_rate_hz: float = 500.0) -> LiftOutcome:
    """Drive the simulator with physics through one lift's targets and score it (see the module docstring).

    ``touch_out``, when given, receives the robot's touch as the node publishes it: (first_sample, (n, 3)
    grip_force_n, load_force_n, object_height_m) chunks, sample 0 at window time 0, at ``touch_rate_hz``.
    """
    sim = PandaSimulation(setup.map, setup.sim_config())
    gate = stream.gate
    if gate is not None:  # the robot's touch on the lift record's rows, for the copilot's machine
        gate.start()
        sim.enable_touch_stream(1.0 / gate.rate_hz, stream.touch_first_s, 0)
    elif touch_out is not None:
        sim.enable_touch_stream(1.0 / touch_rate_hz, 0.0, 0)
    order = np.argsort(stream.arrival_s, kind="stable")
    arrival, refers = stream.arrival_s[order], stream.refers_s[order]
    mid, ap, sent = stream.midpoint_m[order], stream.aperture_m[order], stream.delivered[order].copy()
    first = np.flatnonzero(sent & np.isfinite(mid).all(axis=1))
    if first.size:  # the arm starts at rest where the lift's first target is
        sim.place_arm(mid[first[0]])
    mon = LiftMonitor(setup.thresholds, sim.scene.grasp_offset_m, sim.scene.object_home_m, task.led_on_s,
                      key=task.key, source=stream.name)
    tick, i, n = setup.control_period_s, 0, len(arrival)
    reset_done = False
    t_end = float(task.duration_s)
    t = 0.0
    while t < t_end - 1e-9:
        t_next = min(t + tick, t_end)
        while i < n and arrival[i] < t_next:  # targets planned as they arrive, within the tick
            sim.advance_to(max(arrival[i], sim.time_s))
            if np.isfinite(ap[i]):
                sim.set_aperture(ap[i])
            if gate is not None:
                gate.add_touch(sim.take_touch_samples())
                sent[i] = gate.decide(int(order[i]))
            if sent[i]:
                sim.submit_target(mid[i], stamp_s=refers[i])
            i += 1
        sim.advance_to(t_next)
        if not reset_done and sim.time_s >= task.led_on_s - 1e-9:
            reset_done = True
            if object_reset_due(sim):
                sim.reset_object()
        mon.observe(sim.time_s, sim.ee_position_m, sim.object_position_m, sim.touch.read(sim.data), t_next - t)
        if gate is not None:
            gate.add_touch(sim.take_touch_samples())
        elif touch_out is not None:
            touch_out.extend(sim.take_touch_samples())
        t = t_next
    out = mon.finish(task.events)
    if gate is not None:
        out.accepted_fraction = float(np.mean(sent)) if len(sent) else math.nan
    steps = sim.counters["physics_steps"]
    out.physics_step_ms = 1e3 * sim.step_wall_s / steps if steps else math.nan
    return out


def _run_one(args) -> dict:
    setup, task, stream = args
    t0 = time.perf_counter()
    out = simulate_lift(setup, task, stream).to_dict()
    out["wall_s"] = time.perf_counter() - t0
    return out


def evaluate_lifts(setup: EvalSetup, jobs: Sequence[tuple[LiftTask, TargetStream]], *, workers: int | None = None
                   ) -> list[LiftOutcome]:
    """Simulate every (lift, stream) job, in parallel over ``workers`` processes (default: the CPUs; 1: here).

    Returns
    -------
    list of LiftOutcome, in the order of ``jobs`` (each with ``wall_s`` in its dict form).
    """
    args = [(setup, task, stream) for task, stream in jobs]
    workers = int(workers or os.cpu_count() or 1)
    if workers <= 1 or len(args) <= 1:
        rows = [_run_one(a) for a in args]
    else:
        import multiprocessing as mp

        with ProcessPoolExecutor(max_workers=min(workers, len(args)), mp_context=mp.get_context("spawn")) as ex:
            rows = list(ex.map(_run_one, args))
    outs = []
    for r in rows:
        o = LiftOutcome.from_dict(r)
        o.wall_s = r["wall_s"]
        outs.append(o)
    return outs


# ---------------------------------------------------------------------------------------------------
# Sources
# ---------------------------------------------------------------------------------------------------
def lift_task(lift) -> LiftTask:
    """The LiftTask of a ``bci_data.dataset.Lift``."""
    ev = lift.events.as_dict()
    led = float(ev.get("led_on_s", math.nan))
    return LiftTask(key=(lift.participant, lift.series, lift.lift), duration_s=float(lift.duration_s),
                    led_on_s=led if math.isfinite(led) else 2.0, events=ev)


def scheduled_rows(n_samples: int, step: int, delay: int) -> tuple[np.ndarray, np.ndarray]:
    """Last samples of a decoder's windows every ``step`` samples and the rows they refer to (``delay``
    later), both inside the lift."""
    last = np.arange(step - 1, n_samples - delay, step)
    return last, last + delay


def recorded_stream(lift, *, step: int = 50, delay: int = 100) -> TargetStream:
    """The participant's own hand on the decoder's schedule (see the module docstring)."""
    last, rows = scheduled_rows(lift.n_samples, step, delay)
    rate = float(lift.eeg_rate_hz)
    index, thumb = lift.index_m[rows], lift.thumb_m[rows]
    return TargetStream("recorded", last / rate, rows / rate, 0.5 * (index + thumb),
                        np.linalg.norm(index - thumb, axis=1))


class _TemplateRecord:
    """A ``bci_data.dataset.Lift`` seen as the record ``CueLockedTemplate`` reads."""

    def __init__(self, lift):
        self.lift = lift
        self.key = (lift.participant, lift.series, lift.lift)
        self.events, self.eeg_t_s = lift.events, lift.eeg_t_s
        self.eeg_rate_hz, self.n_samples = lift.eeg_rate_hz, lift.n_samples
        self.targets_m = lift.targets_m


def fit_template(train_lifts: Sequence):
    """The cue-locked timing template fitted on ``train_lifts`` (``bci_data.dataset.Lift``)."""
    from bci_learning.timing_baselines import CueLockedTemplate

    return CueLockedTemplate.fit([_TemplateRecord(L) for L in train_lifts])


def template_stream(template, lift, *, step: int = 50, delay: int = 100) -> TargetStream:
    """The cue-locked template's points for one lift, on the decoder's schedule."""
    last, rows = scheduled_rows(lift.n_samples, step, delay)
    y = template.predict(_TemplateRecord(lift), rows)
    rate = float(lift.eeg_rate_hz)
    return TargetStream("template", last / rate, rows / rate, 0.5 * (y[:, :3] + y[:, 3:]),
                        np.linalg.norm(y[:, :3] - y[:, 3:], axis=1))


def random_drop(stream: TargetStream, fraction: float, seed: int) -> TargetStream:
    """The same points with ``fraction`` of them not sent (at random, the aperture still following)."""
    if not 0.0 <= fraction < 1.0:
        raise ValueError(f"drop fraction must be in [0, 1), got {fraction}")
    rng = np.random.default_rng(seed)
    n = len(stream.arrival_s)
    keep = np.ones(n, bool)
    keep[rng.choice(n, size=int(round(fraction * n)), replace=False)] = False
    return TargetStream("random", stream.arrival_s, stream.refers_s, stream.midpoint_m, stream.aperture_m, keep)


# ---------------------------------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------------------------------
def parse_lifts(spec: str) -> list[int]:
    """'1-4,7' -> [1, 2, 3, 4, 7]."""
    out = []
    for part in str(spec).split(","):
        part = part.strip()
        if not part:
            continue
        try:
            if "-" in part:
                a, b = part.split("-", 1)
                out += list(range(int(a), int(b) + 1))
            else:
                out.append(int(part))
        except ValueError:
            raise ValueError(f"--lifts {spec!r}: expected lift numbers and ranges like '1-4,7'") from None
    if not out:
        raise ValueError(f"--lifts {spec!r} names no lift")
    return out


def plot_rates(rates: dict, path: Path) -> Path:
    """A PNG of each outcome's rate per source, with the 95 % intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    srcs = list(rates)
    fig, ax = plt.subplots(figsize=(1.8 + 1.6 * len(OUTCOMES), 3.6))
    w = 0.8 / max(1, len(srcs))
    for j, s in enumerate(srcs):
        x = np.arange(len(OUTCOMES)) + (j - (len(srcs) - 1) / 2) * w
        r = np.array([rates[s][o]["rate"] for o in OUTCOMES], float)
        lo = np.array([rates[s][o]["lo"] for o in OUTCOMES], float)
        hi = np.array([rates[s][o]["hi"] for o in OUTCOMES], float)
        ax.bar(x, 100 * r, w, label=f"{s} ({rates[s]['n_simulated']} lifts)",
               yerr=100 * np.vstack([r - lo, hi - r]), capsize=3)
    ax.set_xticks(np.arange(len(OUTCOMES)), OUTCOMES)
    ax.set_ylabel("lifts (%), 95 % bootstrap interval")
    ax.set_ylim(0, 105)
    ax.set_title("Task outcome per target source (simulated Panda, physics)")
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _args(argv):
    p = argparse.ArgumentParser(prog="python -m mujoco_sim_node.task_eval", description=__doc__.split("\n\n")[0])
    p.add_argument("--dataset", required=True, help="WAY-EEG-GAL folder (or the stand-in's)")
    p.add_argument("--participant", type=int, default=1)
    p.add_argument("--series", type=int, default=1, help="series of --lifts (numbers)")
    p.add_argument("--lifts", default="1-6", help="lifts of --series evaluated, e.g. '1-6,9' (default 1-6), or 'test': "
                   "the decoder's test lifts (the template then fitted on its training lifts)")
    p.add_argument("--sources", default="recorded,template,random",
                   help=f"comma-separated, of {', '.join(SOURCES)} (default recorded,template,random)")
    p.add_argument("--decoder", default="", help="decoder checkpoint (default: the default EEG decoder)")
    p.add_argument("--copilot", default="", help="copilot checkpoint (default: the decoder's default copilot)")
    p.add_argument("--drop-fraction", type=float, default=0.2,
                   help="random: fraction of points dropped when no copilot ran (else the copilot's)")
    p.add_argument("--timestep-s", type=float, default=0.001, help="physics step, s")
    p.add_argument("--workers", type=int, default=0, help="processes (default: the CPUs)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="", help="folder for task_eval.json and task_eval.png")
    return p.parse_args(argv)


def main(argv=None) -> int:
    a = _args(argv)
    from .task_sources import collect_jobs

    try:
        setup, jobs, info = collect_jobs(a)
    except ValueError as e:
        print(f"task_eval: {e}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    outs = evaluate_lifts(setup, jobs, workers=a.workers or None)
    wall = time.perf_counter() - t0
    by_src: dict[str, list[LiftOutcome]] = {}
    for o in outs:
        by_src.setdefault(o.source, []).append(o)
    rates = {s: outcome_rates(v, seed=a.seed) for s, v in by_src.items()}
    for s, v in by_src.items():  # the lockstep copilot's share of points that moved the arm
        acc = [o.accepted_fraction for o in v if math.isfinite(o.accepted_fraction)]
        if acc:
            rates[s]["accepted_fraction"] = float(np.mean(acc))
    print(format_lift_rows(outs))
    print()
    print(format_rates_table(rates))
    sim_s = sum(t.duration_s for t, _ in jobs)
    step_ms = float(np.nanmedian([o.physics_step_ms for o in outs])) if outs else math.nan
    lift_wall = float(np.sum([getattr(o, "wall_s", math.nan) for o in outs]))
    print(f"\n{len(jobs)} simulated lifts ({sim_s:.0f} s of physics at {1 / setup.timestep_s:.0f} Hz) in {wall:.1f} s "
          f"wall; one physics step {step_ms:.3f} ms (median over lifts), each lift in lockstep at "
          f"{sim_s / lift_wall:.1f}x real time in its process; thresholds {setup.thresholds}")
    result = {"rates": rates, "lifts": [o.to_dict() for o in outs], "wall_s": wall, "simulated_s": sim_s,
              "physics_step_ms_median": step_ms, "lockstep_real_time_factor": sim_s / lift_wall,
              "thresholds": setup.thresholds.__dict__, "timestep_s": setup.timestep_s, **info}
    if a.out:
        out = Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "task_eval.json").write_text(json.dumps(result, indent=1, default=float))
        plot_rates(rates, out / "task_eval.png")
        print(f"wrote {out / 'task_eval.json'} and {out / 'task_eval.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
