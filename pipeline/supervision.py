"""Bringing the graph up, starting the source, following the run, restarting or stopping dead
nodes, draining, and handing the monitor's record to the report."""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from .config import (EXIT_CONFIG, EXIT_INTERRUPTED, EXIT_NODE_FAILED, EXIT_OK, NODE_NAMES, REPLAY_KINDS, graph_nodes,
    local_nodes)
from .node_specs import (_recorded_topics, expected_windows_in_segments, node_parameters, node_specs, readiness,
    scheduling_summary, sensor_topic_of)
from .prepare import _split_of_run, _timing_baselines, _training_mean_midpoint


SOURCE_STATUS = "eeg_source_node"  # the source's /diagnostics status name starts with this (replay or lsl)
MONITOR_NICENESS = 10
#: each node's /diagnostics status name (its start); the source's is SOURCE_STATUS
NODE_STATUS = {"decoder": "decoder_node", "copilot": "copilot_node", "sim": "mujoco_sim_node"}
#: s after the graph view is complete that the start waits for a publisher to report its matches at all
#: (every node of the project reports them within its first diagnostics period, 1 s)
REPORT_GRACE_S = 5.0


class Interrupt:
    """First SIGINT/SIGTERM: stop the graph in order. A second one: stop at once."""

    def __init__(self):
        self.event = threading.Event()
        self.count = 0
        self.signal_name = ""

    def install(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handler)

    def _handler(self, signum, _frame):
        self.count += 1
        self.signal_name = signal.Signals(signum).name
        self.event.set()
        if self.count > 1:
            raise KeyboardInterrupt


def _yield_cpu(niceness: int) -> None:
    """Raise the calling thread's niceness by `niceness` (Linux: a thread's own; threads it starts
    inherit it, the rest of the process keeps its own). Elsewhere, or where refused, nothing."""
    if niceness and hasattr(os, "setpriority") and sys.platform.startswith("linux"):
        try:
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(),
                           os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) + niceness)
        except OSError:
            pass


def _start_monitor(niceness: int, record_dir: Path | None = None):
    """The monitor (its own rclpy context, its node, its executor spinning) from a thread that yields
    the CPU to the graph's nodes: that thread, and the DDS threads its participant starts, run at
    `niceness` more than this process (the nodes, started from the main thread, keep this process's).
    On a busy machine the monitor's bookkeeping of every message then waits rather than a node's hop (a
    message woke the monitor as often as the node it was for, on a 2-core machine between them the
    publisher's next step); the latencies it reports come from the times the messages carry, not from
    when it got them. Its per-window record goes to files in `record_dir` (pipeline.window_record).
    Returns (monitor, executor)."""
    import queue as queue_mod

    made: queue_mod.SimpleQueue = queue_mod.SimpleQueue()

    def body():
        try:
            import rclpy

            from bci_common.node import make_executor
            from pipeline.monitor import PipelineMonitor

            _yield_cpu(niceness)
            rclpy.init(args=["--ros-args", "--log-level", "warn"],
                       signal_handler_options=rclpy.SignalHandlerOptions.NO)
            monitor = PipelineMonitor(record_dir=record_dir)
            executor = make_executor()
            executor.add_node(monitor)
        except BaseException as e:
            made.put(e)
            return
        made.put((monitor, executor))
        executor.spin()

    threading.Thread(target=body, daemon=True, name="monitor").start()
    got = made.get()
    if isinstance(got, BaseException):
        raise got
    return got


@dataclass
class _Graph:
    """What a run holds while its graph is up: this host's processes, the monitor, what was asked of the CPUs."""

    group: object
    log_file: object
    interrupt: Interrupt
    monitor: object = None
    executor: object = None
    cpu_latency: object = None  # --low-latency: a PM QoS request held while the graph runs
    scheduling: dict | None = None  # how the nodes were scheduled, read once they are up
    failures: list = field(default_factory=list)
    t0: float = field(default_factory=time.monotonic)


def run(cfg: dict, prepared: dict, out_dir: Path, log, source_env: dict | None = None,
        preparation: dict | None = None) -> int:
    """Start this host's nodes; with the monitor, wait for the whole graph (on every host), start the
    source, supervise, and report (``preparation``: what pipeline.preparation said of its child).
    Returns the exit code."""
    out_dir.mkdir(parents=True, exist_ok=True)
    nodes = local_nodes(cfg)
    specs = _write_run_files(cfg, prepared, out_dir, nodes, source_env)
    if not specs and not cfg["run"]["monitor"]:
        log("nothing to run on this host: no node selected and no monitor")
        return EXIT_CONFIG
    graph = _open_graph(cfg, out_dir, log)
    exit_code = _run_graph(cfg, graph, specs, nodes, log)
    codes, rec, integrity = _close_graph(cfg, graph, specs, log)
    if graph.interrupt.event.is_set():
        exit_code = EXIT_INTERRUPTED
        graph.failures.append(f"interrupted by {graph.interrupt.signal_name}: graph stopped in order")
    rep = _run_report(cfg, prepared, graph, codes, rec, integrity, nodes, exit_code, preparation, log)
    _print_outcome(rep, rec, out_dir, graph, nodes, codes)
    return exit_code


def _write_run_files(cfg: dict, prepared: dict, out_dir: Path, nodes: list[str], source_env) -> list:
    """Each node's parameters and the run's configuration, written to the run folder; the nodes' specs."""
    params = node_parameters(cfg, prepared, out_dir, nodes)
    params_file = out_dir / "parameters.yaml"
    params_file.write_text(yaml.safe_dump(params, sort_keys=False))
    (out_dir / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    return node_specs(cfg, params_file, nodes, source_env)


def _open_graph(cfg: dict, out_dir: Path, log) -> _Graph:
    """The signal handlers, the process group, the CPUs' latency request and (with it) the monitor."""
    from pipeline.processes import ProcessGroup

    interrupt = Interrupt()
    interrupt.install()
    use_monitor = bool(cfg["run"]["monitor"])
    log_file = open(out_dir / "graph.log", "w")
    graph = _Graph(ProcessGroup(log_file=log_file, self_name="monitor" if use_monitor else "runner"), log_file,
                   interrupt)
    if cfg["run"]["cpu_wakeup_latency_us"] >= 0:
        from pipeline.cpu_latency import CpuWakeupLatency

        graph.cpu_latency = CpuWakeupLatency(cfg["run"]["cpu_wakeup_latency_us"])
        if not graph.cpu_latency.acquire():
            log(f"CPU wake-up latency {graph.cpu_latency.description}")
    if use_monitor:
        graph.monitor, graph.executor = _start_monitor(MONITOR_NICENESS, out_dir / "record")
    return graph


def _run_graph(cfg: dict, graph: _Graph, specs: list, nodes: list[str], log) -> int:
    """Start the nodes, bring the graph up and supervise it to its end; the exit code."""
    try:
        for spec in specs:
            graph.group.start(spec)
        if graph.monitor is None:
            log(f"started {', '.join(nodes)} on this host; the host that runs the monitor starts the graph "
                f"and reports")
            return _supervise(cfg, graph.group, None, graph.interrupt, graph.failures, log)
        exit_code = _bring_up(cfg, graph.group, graph.monitor, graph.interrupt, graph.failures, log, graph.t0)
        if exit_code == EXIT_OK:
            graph.scheduling = scheduling_summary(cfg, graph.group)
        if exit_code == EXIT_OK and not graph.interrupt.event.is_set():
            exit_code = _supervise(cfg, graph.group, graph.monitor, graph.interrupt, graph.failures, log)
        return exit_code
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED


def _close_graph(cfg: dict, graph: _Graph, specs: list, log) -> tuple[dict, object, tuple | None]:
    """Stop the nodes in order (the source first), then the monitor: the exit codes, the monitor's
    record and what its gates refused (None without a monitor)."""
    if graph.monitor is not None and _alive(graph.group, "source"):  # interrupted: a live source ends cleanly too
        _stop_live_source(cfg, graph.monitor, log)
    order = [s.name for s in reversed(specs) if s.name != "recorder"] + ["recorder"]
    order = ["source"] + [n for n in order if n != "source"]
    codes = graph.group.stop(order, timeout_s=float(cfg["run"]["shutdown_timeout_s"]))
    rec = integrity = None
    if graph.monitor is not None:
        import rclpy

        graph.executor.shutdown(timeout_sec=1.0)
        rec = graph.monitor.snapshot()
        integrity = (graph.monitor.refusals(), list(graph.monitor.recoveries))
        graph.monitor.destroy_node()
        rclpy.try_shutdown()
    if graph.cpu_latency is not None:
        graph.cpu_latency.release()
    graph.log_file.close()
    if rec is None:
        from pipeline.monitor import Recording

        rec = Recording()
    return codes, rec, integrity


def _expected_windows(cfg: dict, prepared: dict, rec) -> int | None:
    """How many windows the decoder should have cut from what the source sent (None: no decoder here)."""
    from bci_learning.checkpoint_meta import read_decoder_meta

    if not (prepared.get("decoder_checkpoint") and rec.eeg_samples):
        return None
    dmeta = read_decoder_meta(prepared["decoder_checkpoint"])  # the window and step the decoder cuts
    window, step = int(dmeta["window"]), int(cfg["decoder"]["step"]) or int(dmeta["step"])
    return expected_windows_in_segments(rec.eeg_segments, window, step)


def _run_report(cfg, prepared, graph: _Graph, codes, rec, integrity, nodes, exit_code, preparation, log) -> dict:
    """The run's report: accuracy, latency, counts, integrity, resources, hosts and scheduling."""
    from pipeline.processes import describe_exit
    from pipeline.report import build_report

    rep = build_report(rec, config=dict(cfg, prepared=prepared), exit_codes={k: describe_exit(v) for k, v in codes.items()},
                       node_failures=graph.failures, wall_s=time.monotonic() - graph.t0,
                       expected_windows=_expected_windows(cfg, prepared, rec),
                       hold_start_mid_m=_training_mean_midpoint(prepared), timing=_timing_baselines(prepared, log))
    if integrity is not None:  # what each subscriber refused, who else published, what was sent again
        from pipeline.integrity import integrity_section

        speed = float(cfg["source"].get("speed", 1.0)) if cfg["source"]["kind"] in REPLAY_KINDS else 1.0
        rep["stream_integrity"] = integrity_section(rec, integrity[0], integrity[1], wall_s=rep["wall_time_s"],
                                                    speed=speed)
    rep["split"] = _split_of_run(cfg, prepared)
    rep["exit_code"] = exit_code
    rep["resources"] = graph.group.resource_summary()
    rep["peak_rss"] = graph.group.peak_rss_summary(preparation)
    rep["hosts"] = dict(nodes_here=nodes, monitor_here=graph.monitor is not None,
                        discovery=cfg["ros"].get("discovery", ""))
    if graph.cpu_latency is not None:  # asked for: held, or why not
        rep["hosts"]["cpu_wakeup_latency"] = graph.cpu_latency.description
    if graph.scheduling is not None:
        rep["scheduling"] = graph.scheduling
    return rep


def _print_outcome(rep: dict, rec, out_dir: Path, graph: _Graph, nodes: list[str], codes: dict) -> None:
    """Write the report and its artifacts; print it (a host without the monitor: its nodes' exits)."""
    from pipeline.processes import describe_exit
    from pipeline.report import format_report, write_artifacts

    write_artifacts(rep, rec, out_dir)
    if graph.monitor is None:
        print(f"[pipeline] nodes {', '.join(nodes)} ran here; exit codes: "
              + ", ".join(f"{k} {describe_exit(v)}" for k, v in codes.items())
              + "; the host that runs the monitor has the run's report", flush=True)
    else:
        print(format_report(rep), flush=True)
    print(f"artifacts in {out_dir}", flush=True)


def _bring_up(cfg, group, monitor, interrupt, failures, log, t0) -> int:
    """Wait until every node of the graph (here and on other hosts) is up and its subscriptions are
    matched, then start the source. Returns EXIT_OK, or EXIT_NODE_FAILED with the reason in failures."""
    from pipeline.processes import describe_exit

    want_nodes, want_subs = readiness(cfg)

    seen_since = []  # when the graph view was first complete

    touch = "/robot/touch" if sensor_topic_of(cfg) == "/robot/touch" else None
    touch_warned = []

    def graph_ready():
        names = monitor.node_names()
        if not want_nodes <= names:
            return False
        if touch and monitor.count_publishers(touch) == 0:
            if not touch_warned and time.monotonic() - t0 > 10.0:
                touch_warned.append(True)
                log(f"copilot.sensors is robot: waiting for a publisher of {touch} (the simulator's touch of the "
                    f"robot: grip_force_n, load_force_n, object_height_m on the EEG sample clock)")
            return False
        if not all(n <= monitor.subscriber_nodes(t) for t, n in want_subs.items()):
            return False
        if not seen_since:
            seen_since.append(time.monotonic())
        # what the graph shows is each node's announcement; the publishers' own matches come next, and
        # a message sent before them is lost to that subscriber: wait for what the nodes report (a
        # publisher of a user's own that reports no matches is not waited for after REPORT_GRACE_S)
        return not _unmatched_endpoints(monitor, want_subs,
                                        require_reports=time.monotonic() - seen_since[0] < REPORT_GRACE_S)

    def dead():
        return [p for p in group.dead() if not p.spec.finishes or p.poll() != 0]

    timeout_s = float(cfg["run"]["startup_timeout_s"])
    deadline = time.monotonic() + timeout_s
    said_waiting = False
    while not graph_ready() and not dead() and time.monotonic() < deadline and not interrupt.event.is_set():
        if not said_waiting and time.monotonic() - t0 > 15.0 and want_nodes <= monitor.node_names():
            from pipeline.bringup import waiting_lines

            said_waiting = True  # every node is up, yet the graph is not: say on the console what it waits for
            for line in waiting_lines(monitor, want_subs, NODE_NAMES):
                log(f"graph not up yet: {line}")
        time.sleep(0.1)
    if interrupt.event.is_set():
        return EXIT_INTERRUPTED
    if dead() or not graph_ready():
        for p in dead():
            failures.append(f"{p.spec.name} died during start-up ({describe_exit(p.poll())}): "
                            + " | ".join(p.log_tail[-3:]))
        if not dead():
            missing = want_nodes - monitor.node_names()
            unmatched = {t: sorted(n - monitor.subscriber_nodes(t)) for t, n in want_subs.items()
                         if not n <= monitor.subscriber_nodes(t)}
            unmatched.update({t: [f"publisher and subscribers not matched ({why})"]
                              for t, why in _unmatched_endpoints(monitor, want_subs).items() if t not in unmatched})
            if touch and monitor.count_publishers(touch) == 0:
                failures.append(f"copilot.sensors is robot, but nothing published {touch} within {timeout_s:g} s: "
                                f"the simulator must publish the robot's touch there (grip_force_n, load_force_n, "
                                f"object_height_m on the EEG sample clock); a simulator without it cannot drive "
                                f"this mode (use copilot.sensors none or recorded)")
            here = set(local_nodes(cfg))
            remote = sorted(NODE_NAMES[n] for n in graph_nodes(cfg) if n not in here and NODE_NAMES[n] in missing)
            failures.append(f"graph did not come up within {timeout_s:g} s; missing nodes: {sorted(missing) or 'none'}"
                            + (f" (expected from other hosts: {remote}; are they running, on ROS_DOMAIN_ID "
                               f"{os.environ.get('ROS_DOMAIN_ID')}, with --network?)" if remote else "")
                            + f"; subscriptions not matched: {unmatched or 'none'}")
        for f in failures:  # on the console at once, not only in the report
            log(f"graph did not come up: {f}")
        return EXIT_NODE_FAILED
    log(f"graph up in {time.monotonic() - t0:.1f} s: {', '.join(sorted(want_nodes))}")
    if not _start_source(monitor, log, deadline=time.monotonic() + timeout_s, interrupt=interrupt):
        failures.append(f"the source did not take ~/start within {timeout_s:g} s")
        return EXIT_NODE_FAILED
    return EXIT_OK


def _start_source(monitor, log, deadline: float, interrupt=None) -> bool:
    """Call the source's ~/start once it says it waits for it: its publishers have matched the graph's
    subscribers, so nothing it sends first is lost (a source of a user's own that publishes no such
    state is started once its service is there)."""
    quiet_since = time.monotonic()
    while time.monotonic() < deadline and not (interrupt is not None and interrupt.event.is_set()):
        state = monitor.diagnostics_value(SOURCE_STATUS, "state")
        if state == "waiting for ~/start" or (state is None and time.monotonic() - quiet_since > 5.0):
            ok = _call_trigger(monitor, f"/{NODE_NAMES['source']}/start", log,
                               timeout_s=max(1.0, min(10.0, deadline - time.monotonic())))
            if ok:
                monitor.forget_diagnostics(SOURCE_STATUS)  # its next status says it streams
            return ok
        if state in ("streaming", "acquiring", "paused"):
            return True
        time.sleep(0.05)
    return False


def _our_subscriptions(monitor, topic: str) -> int:
    """Subscriptions on `topic` of the graph's own nodes and the monitor (a user's extra subscriber, which
    may ask for a QoS that never matches, is not waited for)."""
    ours = set(NODE_NAMES.values()) | {"pipeline_monitor"}
    return sum(1 for i in monitor.get_subscriptions_info_by_topic(topic) if i.node_name in ours)


def _unmatched_endpoints(monitor, topics, node: str | None = None,
                         require_reports: bool = True) -> dict[str, str]:
    """{topic: why} for the data-path topics whose endpoints have not matched each other yet, by what the
    nodes report on /diagnostics (bci_common.matching): every publisher's writer has matched every
    subscription of the graph's nodes on it, and every subscriber's reader a publisher. With `node`
    (a status name), only that node's own endpoints are looked at: its writers and its readers. With
    require_reports false, a topic whose publisher reports nothing is taken as matched."""
    from bci_common.matching import MATCHED_BY_KEY_PREFIX, parse_matched

    out = {}
    statuses = monitor.diagnostics_statuses()
    if node is not None:
        statuses = {n: v for n, v in statuses.items() if n.startswith(node)}
        if not statuses:
            return {"*": f"no /diagnostics from {node} yet"}
    for t in topics:
        writers = {n: m for n, m in monitor.publisher_matches(t).items() if n in statuses}
        if node is None and not writers and require_reports:
            out[t] = "its publisher has reported no matches yet"
            continue
        need = _our_subscriptions(monitor, t)
        short = {n: m[0] for n, m in writers.items() if m[0] < need}
        if short:
            out[t] = ", ".join(f"{n}'s writer has {c} of {need}" for n, c in sorted(short.items()))
            continue
        readers = {n: parse_matched(v, MATCHED_BY_KEY_PREFIX).get(t) for n, v in statuses.items()}
        if node is None:
            readers["the monitor"] = monitor.reader_matches(t)
        alone = sorted(n for n, m in readers.items() if m is not None and m[0] < 1)
        if alone:
            out[t] = f"{', '.join(alone)}'s reader has matched no publisher"
    return out


def _hold_replay(cfg, monitor, name: str, log):
    """Pause the replay while `name` restarts; returns what _restarted_node_back waits for."""
    from std_srvs.srv import SetBool

    _, want_subs = readiness(cfg)
    node = NODE_NAMES[name]
    old = {t: monitor.subscription_gids(t, node) for t, nodes in want_subs.items() if node in nodes}
    # the publishers' match totals now: each must count the restarted node's new subscription once more
    totals = {t: {n: m[1] for n, m in monitor.publisher_matches(t).items()} for t in old}
    # and the monitor's own readers of the node's topics: each must match the node's new writer
    own = {t: monitor.reader_matches(t) for t in _recorded_topics(name)}
    mine = {t: m[1] for t, m in own.items() if m is not None}
    from pipeline.recovery import read_windows

    windows = read_windows(monitor)  # for what it is sent again once back (pipeline.recovery)
    if name in NODE_STATUS:
        monitor.forget_diagnostics(NODE_STATUS[name])  # what it said before it died no longer holds
    client = monitor.create_client(SetBool, f"/{NODE_NAMES['source']}/pause")
    if client.wait_for_service(timeout_sec=2.0):
        fut = client.call_async(SetBool.Request(data=True))
        deadline = time.monotonic() + 5.0
        while not fut.done() and time.monotonic() < deadline:
            time.sleep(0.02)
        log(f"replay paused while {name} restarts")
    monitor.destroy_client(client)
    return name, old, totals, mine, time.monotonic(), windows


def _restarted_node_back(monitor, held, timeout_s: float, log) -> bool:
    """True once the restarted node is back (then the replay resumes), or after timeout_s (the replay
    resumes anyway). Back: its new subscriptions are in the graph, the publishers on those topics have
    matched one more subscription than when it died (their writers deliver to it), its readers have
    matched them, and its own writers have matched the graph's subscribers."""
    name, old, totals, mine, since, windows = held
    node = NODE_NAMES[name]
    back = all(monitor.subscription_gids(t, node) - gids for t, gids in old.items())
    if back:
        now = {t: monitor.publisher_matches(t) for t in totals}
        back = all(n in now[t] and now[t][n][1] > tot for t in now for n, tot in totals[t].items()) and \
            all((monitor.reader_matches(t) or (0, 0))[1] > tot for t, tot in mine.items())
    if back and name in NODE_STATUS:
        back = not _unmatched_endpoints(monitor, set(old) | _recorded_topics(name), node=NODE_STATUS[name])
    if not back and time.monotonic() - since < timeout_s:
        return False
    if back:  # what it missed, from the source's (and the decoder's) history, before the source goes on
        from pipeline.recovery import resend_missed

        resend_missed(monitor, name, windows, NODE_NAMES["source"], NODE_NAMES["decoder"], log)
    _call_trigger(monitor, f"/{NODE_NAMES['source']}/resume", log)
    log(f"{name} is back after {time.monotonic() - since:.1f} s; replay resumed" if back else
        f"{name} not back after {timeout_s:g} s; replay resumed without it")
    return True


def _alive(group, name: str) -> bool:
    """Whether node `name` was started on this host and has not exited."""
    mp = group.procs.get(name)
    return mp is not None and mp.poll() is None


def _stop_live_source(cfg, monitor, log) -> None:
    """A live source (here or on another host) ends at a chunk every subscriber has acknowledged: its
    ~/stop stops the acquisition and waits for the acknowledgements, then the graph may stop it."""
    if cfg["source"]["kind"] == "lsl":
        _call_trigger(monitor, f"/{NODE_NAMES['source']}/stop", log, timeout_s=8.0,
                      missing="the source is stopped as it is")


def _call_trigger(node, service: str, log, timeout_s: float = 10.0,
                  missing: str = "the source starts on its own") -> bool:
    from std_srvs.srv import Trigger

    client = node.create_client(Trigger, service)
    if not client.wait_for_service(timeout_sec=timeout_s):
        log(f"service {service} not available; {missing}")
        return False
    fut = client.call_async(Trigger.Request())
    deadline = time.monotonic() + timeout_s
    while not fut.done() and time.monotonic() < deadline:
        time.sleep(0.02)
    ok = fut.done() and fut.result() is not None and fut.result().success
    log(f"{service}: {fut.result().message if fut.done() and fut.result() else 'no answer'}")
    node.destroy_client(client)
    return bool(ok)


def _supervise(cfg, group, monitor, interrupt, failures, log) -> int:
    """Watch the running graph until the source has finished (here or on another host) and the graph
    drained, the run's duration is over, or a failure. Without a monitor, until this host's finishing
    node ends (or an interrupt)."""
    from pipeline.processes import describe_exit

    here = set(local_nodes(cfg))
    source_here = "source" in here
    duration_s = float(cfg["run"]["duration_s"])
    started = last_start = time.monotonic()
    source_done_at = None
    restart_pending_since = None
    held = None  # a node being restarted while the replay is paused: what _hold_replay returned
    last_counts, stable_since = None, time.monotonic()
    next_sample = 0.0
    lost: set[str] = set()  # non-essential nodes that ended
    while not interrupt.event.is_set():
        now = time.monotonic()
        if now >= next_sample:
            group.sample_resources()
            next_sample = now + 1.0
        for p in group.dead():
            if p.spec.finishes and p.poll() == 0:
                if source_done_at is None:
                    source_done_at = time.monotonic()
                    log(f"{p.spec.name} finished; draining the graph")
                continue
            if p.spec.name == "source" and source_done_at is not None:
                continue  # stopped at the end of the run's duration
            if not p.spec.essential:  # the live view: no part of the data path, the graph runs on
                if p.spec.name not in lost:
                    lost.add(p.spec.name)
                    log(f"{p.spec.name} ended ({describe_exit(p.poll())}: {' | '.join(p.log_tail[-2:])}); "
                        f"the graph runs on without it")
                continue
            why = " | ".join(p.log_tail[-3:]) or "no output"
            failures.append(f"{p.spec.name} ({NODE_NAMES[p.spec.name]}) died: {describe_exit(p.poll())}: {why}")
            if cfg["run"]["on_node_death"] == "restart" and p.restarts < int(cfg["run"]["max_restarts"]):
                log(f"{p.spec.name} died ({describe_exit(p.poll())}); restarting it "
                    f"({p.restarts + 1} of {cfg['run']['max_restarts']})")
                if p.spec.name != "source" and monitor is not None and source_here \
                        and cfg["source"]["kind"] in REPLAY_KINDS + ("lsl",) and source_done_at is None:
                    # hold the source until the restarted node is back and subscribed, then have it sent
                    # what it missed (pipeline.recovery); a live source's inlets keep what comes meanwhile
                    held = _hold_replay(cfg, monitor, p.spec.name, log)
                group.restart(p.spec.name)
                if p.spec.name == "source" and monitor is not None:
                    monitor.forget_diagnostics(SOURCE_STATUS)
                    restart_pending_since = time.monotonic()
            else:
                log(f"{p.spec.name} died ({describe_exit(p.poll())}); stopping the graph")
                return EXIT_NODE_FAILED
        if monitor is None:
            if source_done_at is not None:
                return EXIT_OK
            if duration_s > 0 and time.monotonic() - started > duration_s:
                log(f"duration of {duration_s:g} s reached")
                return EXIT_OK
            time.sleep(0.1)
            continue
        if held is not None and _restarted_node_back(monitor, held, float(cfg["run"]["startup_timeout_s"]), log):
            held = None
        state = monitor.diagnostics_value(SOURCE_STATUS, "state")
        if state == "waiting for ~/start" and time.monotonic() - last_start < 3.0:
            state = None  # a status sent just before the last ~/start
        if state == "waiting for ~/start" and source_done_at is None:
            # the source came back (restarted here or on its own host) and waits to be started again
            if restart_pending_since is None:
                restart_pending_since = time.monotonic()
                log("the source restarted; starting it again")
        if restart_pending_since is not None and state == "waiting for ~/start":
            if _start_source(monitor, log, deadline=time.monotonic() + 10.0, interrupt=interrupt):
                restart_pending_since = None
                last_start = time.monotonic()
        if not source_here and source_done_at is None and state in ("done", "stopped"):
            source_done_at = time.monotonic()
            log(f"the source (on another host) is {state}; draining the graph")
        if duration_s > 0 and source_done_at is None and time.monotonic() - started > duration_s:
            log(f"duration of {duration_s:g} s reached; stopping the source, then draining the graph")
            _stop_live_source(cfg, monitor, log)
            if source_here:
                group.stop(["source"], timeout_s=float(cfg["run"]["shutdown_timeout_s"]))
            source_done_at = time.monotonic()
        if source_done_at is not None:
            counts = monitor.counts()
            if counts != last_counts:
                last_counts, stable_since = counts, time.monotonic()
            quiet = time.monotonic() - stable_since
            # drained: nothing new for 1.5 s and every decoded point judged (the copilot's backlog may take
            # longer than 1.5 s between two batches on a loaded machine)
            judged = not cfg["copilot"]["enabled"] or counts["verdicts"] >= counts["hands"]
            timed_out = time.monotonic() - source_done_at > float(cfg["run"]["drain_timeout_s"])
            if (quiet > 1.5 and judged) or quiet > 5.0 or timed_out:
                if not (quiet > 1.5 and judged):  # a backlog left (or points lost to a restarted copilot)
                    _report_drain_timeout(cfg, group, counts, quiet, failures, log)
                if cfg["sim"]["enabled"]:
                    time.sleep(0.5)  # let the arm reach the last target's trajectory end
                return EXIT_OK
        time.sleep(0.1)
    return EXIT_INTERRUPTED


def _report_drain_timeout(cfg, group, counts: dict, quiet_s: float, failures: list, log) -> None:
    """The graph did not drain (nothing new for 5 s with a backlog left, or run.drain_timeout_s over): say
    what was still missing and have the nodes that were behind print their threads' stacks into graph.log
    (SIGUSR1, see bci_common.node)."""
    behind = []
    if cfg["copilot"]["enabled"] and counts["verdicts"] < counts["hands"]:
        behind.append(("copilot", f"{counts['hands'] - counts['verdicts']} of {counts['hands']} decoded points "
                                  "without a verdict"))
    what = "; ".join(w for _, w in behind) or "messages still arriving"
    log(f"the graph did not drain ({what}; nothing new for {quiet_s:.1f} s); stopping it")
    failures.append(f"graph not drained: {what}")
    for name, _ in behind:
        mp = group.procs.get(name)
        if mp is not None and mp.poll() is None and hasattr(signal, "SIGUSR1"):
            try:
                os.kill(mp.pid, signal.SIGUSR1)
                log(f"{name}: its threads' stacks are in graph.log")
            except OSError:
                pass
    time.sleep(0.5)  # the stack dump reaches the log before the node is stopped
