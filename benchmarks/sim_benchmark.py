"""Benchmark of the simulated Panda: IK solve time, simulation real-time factor, tracking error.

    python benchmarks/sim_benchmark.py [--dataset DIR] [--json out.json]

Prints a JSON object and a table: IK solve time p50/p99 cold (from the ready pose) and warm (from the
previous solution along a path); the real-time factor of the physics (1 kHz) following a lift with
rendering off and on (node defaults 480 x 360 at 10 fps, and 640 x 480 at 30 fps); the RMS tracking error
on a lift at 1x with targets at 10 Hz, delivered 200 ms ahead (as the decoder's are) and at their own time.
With --dataset the lift is a recorded one (participant 1, series 1, lift 1); otherwise the synthetic
minimum-jerk lift of mujoco_sim_node.lift_path.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

import numpy as np
from tqdm import tqdm

from mujoco_sim_node.ik import PandaIK
from mujoco_sim_node.lift_path import lift_path_from_dataset, synthetic_lift
from mujoco_sim_node.render import SceneRenderer
from mujoco_sim_node.simulation import PandaSimulation
from mujoco_sim_node.workspace import DEFAULT_BOX_MAX_M, DEFAULT_BOX_MIN_M, WorkspaceMap


def bench_ik(n_cold: int = 200, n_warm: int = 500) -> dict:
    ik = PandaIK()
    rng = np.random.default_rng(0)
    lo, hi = np.array(DEFAULT_BOX_MIN_M), np.array(DEFAULT_BOX_MAX_M)
    cold = []
    for t in tqdm(lo + rng.random((n_cold, 3)) * (hi - lo), desc="IK cold", unit="solve"):
        cold.append(ik.solve(t).solve_time_s)
    s = np.linspace(0, 4 * np.pi, n_warm)
    path = np.column_stack([0.5 + 0.12 * np.cos(s), 0.2 * np.sin(1.5 * s), 0.37 + 0.1 * np.sin(s)])
    warm, q = [], None
    for p in tqdm(path, desc="IK warm", unit="solve"):
        r = ik.solve(p, q)
        q = r.q_rad
        warm.append(r.solve_time_s)
    ms = lambda a, p: float(np.percentile(a, p) * 1e3)  # noqa: E731
    return {"ik_cold_p50_ms": ms(cold, 50), "ik_cold_p99_ms": ms(cold, 99),
            "ik_warm_p50_ms": ms(warm, 50), "ik_warm_p99_ms": ms(warm, 99)}


def run_lift(path, wm, *, lead_s=0.2, render=None, grasp=None) -> dict:
    """Follow a lift (targets every 50 samples); returns wall time, RTF and tracking error."""
    from mujoco_sim_node.scene import SceneConfig
    from mujoco_sim_node.simulation import SimConfig

    scene = SceneConfig(object_position_m=tuple(wm.apply(grasp)[0])) if grasp is not None else SceneConfig()
    sim = PandaSimulation(wm, SimConfig(scene=scene))
    renderer = SceneRenderer(sim.model, render[0], render[1]) if render else None
    frame_dt = 1.0 / render[2] if render else None
    t_shift = 1.0 - path.t_s[0]
    sub = path.subsample(50)
    sim.submit_target(sub.midpoint_m[0], stamp_s=0.8)
    next_frame, frames = 0.0, 0
    t0 = time.perf_counter()
    try:
        for t, p, ap in zip(sub.t_s + t_shift, sub.midpoint_m, sub.aperture_m):
            deliver = t - lead_s
            while renderer is not None and next_frame <= deliver:
                sim.advance_to(next_frame)
                renderer.render(sim.data, {k: sim.path(k) for k in ("target", "true", "ee")}, sim.time_s)
                frames += 1
                next_frame += frame_dt
            sim.advance_to(deliver)
            sim.submit_target(p, stamp_s=t)
            sim.set_true_hand(p)
            sim.set_aperture(ap)
        sim.advance_to(path.t_s[-1] + t_shift)
    finally:
        if renderer is not None:
            renderer.close()
    wall = time.perf_counter() - t0
    ee = sim.path("ee")
    ref = wm.apply(path.midpoint_m)[0]
    sel = ee[:, 0] >= path.t_s[0] + t_shift
    refi = np.column_stack([np.interp(ee[sel, 0] - t_shift, path.t_s, ref[:, k]) for k in range(3)])
    err = np.linalg.norm(ee[sel, 1:] - refi, axis=1)
    return {"sim_s": sim.time_s, "wall_s": wall, "rtf": sim.time_s / wall, "frames": frames,
            "rms_m": float(np.sqrt(np.mean(err ** 2))), "max_m": float(err.max()),
            "max_joint_speed_ratio": sim.max_speed_ratio}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dataset", help="WAY-EEG-GAL folder (participant 1, series 1, lift 1)")
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args(argv)
    grasp = None
    if args.dataset:
        from bci_data.dataset import WayEegGal
        lifts = WayEegGal(args.dataset).lifts(1, 1)
        wm = WorkspaceMap.fit_lifts(lifts)
        path = lift_path_from_dataset(lifts[0])
        i = int(np.searchsorted(lifts[0].eeg_t_s, lifts[0].events.first_digit_touch_s))
        grasp = lifts[0].midpoint_m[min(i, len(lifts[0].eeg_t_s) - 1)]
    else:
        path = synthetic_lift()
        wm = WorkspaceMap.fit(np.concatenate([path.index_m, path.thumb_m, path.midpoint_m]))
        grasp = path.object_m[0]
    res = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
                      f"load {os.getloadavg()[0]:.1f}", "lift": path.source}
    res.update(bench_ik())
    runs = {}
    for name, kw in tqdm([("off_lead200", dict(lead_s=0.2)), ("off_lead0", dict(lead_s=0.0)),
                          ("render_480x360_10fps", dict(lead_s=0.2, render=(480, 360, 10.0))),
                          ("render_640x480_30fps", dict(lead_s=0.2, render=(640, 480, 30.0)))],
                         desc="lift runs", unit="run"):
        runs[name] = run_lift(path, wm, grasp=grasp, **kw)
    res["rtf_render_off"] = runs["off_lead200"]["rtf"]
    res["rtf_render_480x360_10fps"] = runs["render_480x360_10fps"]["rtf"]
    res["rtf_render_640x480_30fps"] = runs["render_640x480_30fps"]["rtf"]
    res["tracking_rms_m_lead200ms"] = runs["off_lead200"]["rms_m"]
    res["tracking_max_m_lead200ms"] = runs["off_lead200"]["max_m"]
    res["tracking_rms_m_lead0"] = runs["off_lead0"]["rms_m"]
    res["tracking_max_m_lead0"] = runs["off_lead0"]["max_m"]
    res["max_joint_speed_ratio"] = max(r["max_joint_speed_ratio"] for r in runs.values())
    print(json.dumps(res, indent=2))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
    rows = [("IK cold p50 / p99", f"{res['ik_cold_p50_ms']:.2f} / {res['ik_cold_p99_ms']:.2f} ms"),
            ("IK warm p50 / p99", f"{res['ik_warm_p50_ms']:.2f} / {res['ik_warm_p99_ms']:.2f} ms"),
            ("RTF, rendering off", f"{res['rtf_render_off']:.1f} x"),
            ("RTF, rendering 480x360 @ 10 fps", f"{res['rtf_render_480x360_10fps']:.2f} x"),
            ("RTF, rendering 640x480 @ 30 fps", f"{res['rtf_render_640x480_30fps']:.2f} x"),
            ("tracking RMS / max, 10 Hz, 200 ms ahead", f"{res['tracking_rms_m_lead200ms'] * 100:.2f} / "
                                                        f"{res['tracking_max_m_lead200ms'] * 100:.2f} cm"),
            ("tracking RMS / max, 10 Hz, on time", f"{res['tracking_rms_m_lead0'] * 100:.2f} / "
                                                   f"{res['tracking_max_m_lead0'] * 100:.2f} cm"),
            ("peak joint speed / limit", f"{res['max_joint_speed_ratio']:.2f}")]
    w = max(len(r[0]) for r in rows)
    print(f"\n{'figure':<{w}}  value\n{'-' * w}  {'-' * 20}")
    for k, v in rows:
        print(f"{k:<{w}}  {v}")
    print(f"({res['machine']}; {res['lift']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
