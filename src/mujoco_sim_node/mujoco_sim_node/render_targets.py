"""Replay a recorded list of targets through the simulator and render it to a clip and PNG stills.

    python -m mujoco_sim_node.render_targets --targets targets.csv --out clip.mp4
    python -m mujoco_sim_node.render_targets --dataset DIR --participant 1 --series 1 --lift 3 --out lift.mp4

Targets file: ``.csv`` with a header naming at least ``t_s, x, y, z`` (m, in ``--frame``, default
``way_eeg_gal``), optionally ``true_x, true_y, true_z`` (the recorded hand, drawn in blue) and
``aperture_m`` (index-thumb distance driving the gripper); or ``.npy``, an (N, 4) array t, x, y, z,
(N, 7) adding the true hand, or (N, 8) adding the aperture. With ``--dataset`` a recorded lift's true
midpoint is the target (sampled every ``--step`` samples, the decoder's 50 by default), its aperture
drives the gripper, and the map is fitted on that participant's lifts. Prints a JSON summary (frames,
tracking RMS error, peak joint speed against the limits) and writes PNG stills and a tracking plot
(``<stem>_tracking.png``: target, recorded hand and end effector per axis) beside the clip.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

import numpy as np  # noqa: E402

from .workspace import SOURCE_FRAME, WorkspaceMap  # noqa: E402


def read_targets(path) -> dict:
    """Read a targets file (see the module docstring) into arrays t_s (N,), xyz (N, 3), true (N, 3) or
    None, aperture (N,) or None."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"targets file {path} does not exist")
    if path.suffix.lower() == ".npy":
        a = np.load(path)
        if a.ndim != 2 or a.shape[1] not in (4, 7, 8):
            raise ValueError(f"{path}: expected an (N, 4), (N, 7) or (N, 8) array (t, x, y, z[, true x, y, z]"
                             f"[, aperture]), got shape {a.shape}")
        return {"t_s": a[:, 0], "xyz": a[:, 1:4], "true": a[:, 4:7] if a.shape[1] >= 7 else None,
                "aperture": a[:, 7] if a.shape[1] == 8 else None}
    if path.suffix.lower() != ".csv":
        raise ValueError(f"targets file {path} must be .csv or .npy, got {path.suffix!r}")
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{path}: no rows")
    cols = set(rows[0])
    need = {"t_s", "x", "y", "z"}
    if not need <= cols:
        raise ValueError(f"{path}: header has {sorted(cols)}, needs at least {sorted(need)}")
    col = lambda n: np.array([float(r[n]) if r[n] not in ("", None) else np.nan for r in rows])  # noqa: E731
    true = np.column_stack([col("true_x"), col("true_y"), col("true_z")]) if {"true_x", "true_y", "true_z"} <= cols else None
    return {"t_s": col("t_s"), "xyz": np.column_stack([col("x"), col("y"), col("z")]), "true": true,
            "aperture": col("aperture_m") if "aperture_m" in cols else None}


@dataclass
class ReplayTargets:
    """Targets to replay, checked: times t_s (N,) increasing strictly, points xyz (N, 3), the recorded
    hand true (N, 3) or None, the aperture (N,) or None."""

    t_s: np.ndarray
    xyz: np.ndarray
    true: np.ndarray | None
    aperture: np.ndarray | None

    @classmethod
    def from_dict(cls, targets: dict) -> "ReplayTargets":
        """From the dict :func:`read_targets` returns; ValueError naming what is wrong."""
        t = np.asarray(targets["t_s"], float)
        xyz = np.asarray(targets["xyz"], float)
        if t.ndim != 1 or xyz.shape != (t.size, 3) or t.size < 2:
            raise ValueError(f"targets need t_s (N,) and xyz (N, 3) with N >= 2, got {t.shape} and {xyz.shape}")
        if np.any(np.diff(t) <= 0):
            raise ValueError("targets' t_s must increase strictly")
        return cls(t, xyz, targets.get("true"), targets.get("aperture"))


class _Filming:
    """The clip and stills of a replay: frames at ``fps`` of simulation time, stills on request.
    With ``out`` None it renders nothing and the simulation only advances where the replay takes it."""

    def __init__(self, sim, out, fps: float, width: int, height: int, t_shift: float, first_frame_s: float):
        self.sim, self.out, self.fps, self.t_shift = sim, out, fps, t_shift
        self.next_frame = first_frame_s
        self.renderer = self.writer = None
        self.still_paths: list = []
        if out is not None:
            from .render import ClipWriter, SceneRenderer
            self.renderer = SceneRenderer(sim.model, width, height)
            self.writer = ClipWriter(out, fps)

    @property
    def on(self) -> bool:
        return self.writer is not None

    def _render(self):
        sim = self.sim
        return self.renderer.render(sim.data, {k: sim.path(k) for k in ("target", "true", "ee")},
                                    sim.time_s - self.t_shift)

    def frames_until(self, t_sim: float) -> None:
        """Step the simulation frame by frame up to ``t_sim``, writing a frame at each."""
        while self.writer is not None and self.next_frame <= t_sim:
            self.sim.advance_to(self.next_frame)
            self.writer.append(self._render())
            self.next_frame += 1.0 / self.fps

    def still(self) -> None:
        """Save the current view as the next ``<stem>_still<k>.png``."""
        from .render import save_png

        out = Path(self.out)
        self.still_paths.append(save_png(out.with_name(f"{out.stem}_still{len(self.still_paths)}.png"),
                                         self._render()))

    @property
    def frames(self) -> int:
        return self.writer.frames_written if self.writer is not None else 0

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
        if self.renderer is not None:
            self.renderer.close()


def _replay_simulation(workspace_map: WorkspaceMap, frame_id: str, grasp_point_m):
    """A simulation whose scene's box is the map's, the object at ``grasp_point_m`` (in ``frame_id``)."""
    from .scene import SceneConfig
    from .simulation import PandaSimulation, SimConfig

    scene = SceneConfig(box_min_m=tuple(workspace_map.box_min_m), box_max_m=tuple(workspace_map.box_max_m))
    if grasp_point_m is not None:
        g = workspace_map.apply(np.asarray(grasp_point_m, float))[0] if frame_id == SOURCE_FRAME else np.asarray(grasp_point_m, float)
        scene.object_position_m = tuple(g)
    return PandaSimulation(workspace_map, SimConfig(scene=scene))


def _deliver_targets(sim, tg: ReplayTargets, film: _Filming, *, frame_id: str, lead_s: float, t_shift: float,
                     still_times: set, progress: bool) -> None:
    """Deliver each target ``lead_s`` before its time (with the recorded hand and the aperture),
    filming on the way, then run on for half a second and take the last still."""
    from tqdm import tqdm

    t = tg.t_s
    for i in tqdm(range(t.size), desc="replay", unit="target", disable=not progress):
        t_sim = t[i] + t_shift
        # step to when this target is delivered, rendering frames on the way
        deliver = max(t_sim - lead_s, sim.time_s)
        film.frames_until(deliver)
        sim.advance_to(deliver)
        sim.submit_target(tg.xyz[i], frame_id, stamp_s=t_sim)
        if tg.true is not None and np.all(np.isfinite(tg.true[i])):
            sim.set_true_hand(tg.true[i], frame_id)
        if tg.aperture is not None:
            sim.set_aperture(float(tg.aperture[i]))
        if film.on and i in still_times and i < t.size - 1:
            film.still()
    end = t[-1] + t_shift + 0.5
    film.frames_until(end)
    sim.advance_to(end)
    if film.on:
        film.still()


def _tracking(sim, tg: ReplayTargets, workspace_map: WorkspaceMap, frame_id: str, t_shift: float
              ) -> tuple[np.ndarray, dict]:
    """The end effector's distance (m) to the mapped targets at the targets' own times, and the
    traces (targets, recorded hand and end effector, in the robot's base frame)."""
    t, xyz, true = tg.t_s, tg.xyz, tg.true
    ee = sim.path("ee")
    if frame_id == SOURCE_FRAME:
        ref = workspace_map.apply(xyz)[0]
    else:
        ref = xyz
    ok = np.all(np.isfinite(ref), axis=1)
    sel = (ee[:, 0] >= t[0] + t_shift) & (ee[:, 0] <= t[-1] + t_shift)
    refi = np.column_stack([np.interp(ee[sel, 0] - t_shift, t[ok], ref[ok, k]) for k in range(3)])
    err = np.linalg.norm(ee[sel, 1:] - refi, axis=1)
    true_base = None
    if true is not None:
        true_base = workspace_map.apply(true)[0] if frame_id == SOURCE_FRAME else np.asarray(true, float)
    traces = {"t_s": t.tolist(), "target_m": ref.tolist(), "true_m": None if true_base is None else true_base.tolist(),
              "ee_t_s": (ee[sel, 0] - t_shift).tolist(), "ee_m": ee[sel, 1:].tolist()}
    return err, traces


def replay(targets: dict, workspace_map: WorkspaceMap, *, out=None, frame_id: str = SOURCE_FRAME, fps: float = 20.0,
           width: int = 640, height: int = 480, lead_s: float = 0.0, stills: int = 3, grasp_point_m=None,
           settle_s: float = 1.0, progress: bool = True) -> dict:
    """Drive the simulator with ``targets`` and optionally render.

    Parameters
    ----------
    targets : dict
        As :func:`read_targets` returns.
    workspace_map : WorkspaceMap
    out : path-like, optional
        Clip (.mp4 or .gif); PNG stills go beside it as ``<stem>_still<k>.png``.
    frame_id : str
        Frame of the target points.
    fps : float
        Frames per second of simulation time.
    lead_s : float
        Each target is delivered this long before its time (as a decoder predicting ahead delivers it).
    stills : int
        Number of PNG stills, evenly spread (the last at the end).
    grasp_point_m : array-like, shape (3,), optional
        Where the object is grasped, in ``frame_id``.
    settle_s : float
        The arm is sent to the first target this long before the replay starts.

    Returns
    -------
    dict
        Summary: frames, clip, stills, tracking RMS/max error (m), max joint speed ratio, counters.
    """
    tg = ReplayTargets.from_dict(targets)
    t = tg.t_s
    sim = _replay_simulation(workspace_map, frame_id, grasp_point_m)
    t_shift = settle_s - t[0]  # simulation time = target time + t_shift
    film = _Filming(sim, out, fps, width, height, t_shift, first_frame_s=settle_s)
    still_times = set(np.linspace(0, t.size - 1, max(int(stills), 0)).round().astype(int).tolist()) if stills else set()
    try:
        sim.submit_target(tg.xyz[0], frame_id, stamp_s=settle_s * 0.8)
        _deliver_targets(sim, tg, film, frame_id=frame_id, lead_s=lead_s, t_shift=t_shift,
                         still_times=still_times, progress=progress)
        frames = film.frames
    finally:
        film.close()
    err, traces = _tracking(sim, tg, workspace_map, frame_id, t_shift)
    return {"frames": int(frames), "clip": str(out) if out else None, "stills": [str(p) for p in film.still_paths],
            "traces": traces,
            "duration_s": float(t[-1] - t[0]), "n_targets": int(t.size),
            "tracking_rms_m": float(np.sqrt(np.mean(err ** 2))) if err.size else float("nan"),
            "tracking_max_m": float(err.max()) if err.size else float("nan"),
            "max_joint_speed_ratio": float(sim.max_speed_ratio), "lead_s": float(lead_s),
            "counters": {k: int(v) for k, v in sim.counters.items()}, "map": workspace_map.to_dict()}


def plot_tracking(summary: dict, path) -> Path:
    """PNG of the target (mapped), recorded hand and end effector per axis over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = summary["traces"]
    fig, axes = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True)
    for k, ax in enumerate(axes):
        ax.plot(tr["t_s"], np.asarray(tr["target_m"])[:, k], color="tab:green", lw=1.5, label="target (mapped)")
        if tr.get("true_m") is not None:
            ax.plot(tr["t_s"], np.asarray(tr["true_m"])[:, k], color="tab:blue", lw=1, ls="--", label="recorded hand")
        ax.plot(tr["ee_t_s"], np.asarray(tr["ee_m"])[:, k], color="tab:red", lw=1, label="end effector")
        ax.set_ylabel(f"{'xyz'[k]} in panda_link0 (m)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"tracking RMS {summary['tracking_rms_m'] * 100:.2f} cm, max {summary['tracking_max_m'] * 100:.2f} cm")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mujoco_sim_node.render_targets", description=__doc__.split("\n\n")[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--targets", type=Path, help=".csv or .npy list of targets (see above)")
    src.add_argument("--dataset", type=Path, help="WAY-EEG-GAL folder: replay a recorded lift's true midpoint")
    ap.add_argument("--participant", type=int, default=1)
    ap.add_argument("--series", type=int, default=1)
    ap.add_argument("--lift", type=int, default=1, help="1-based lift number in the series")
    ap.add_argument("--step", type=int, default=50, help="samples between targets with --dataset (500 Hz)")
    ap.add_argument("--frame", default=SOURCE_FRAME, help="frame of the targets: way_eeg_gal or panda_link0")
    ap.add_argument("--map-file", type=Path, help="workspace map JSON (else fitted on the targets or lifts)")
    ap.add_argument("--out", type=Path, required=True, help="clip to write (.mp4 or .gif)")
    ap.add_argument("--fps", type=float, default=20.0)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--lead-s", type=float, default=0.0, help="deliver each target this long before its time")
    ap.add_argument("--stills", type=int, default=3)
    args = ap.parse_args(argv)
    try:
        grasp = None
        if args.dataset is not None:
            from bci_data.dataset import WayEegGal

            from .lift_path import lift_path_from_dataset
            ds = WayEegGal(args.dataset)
            lifts = ds.lifts(args.participant, args.series)
            if not 1 <= args.lift <= len(lifts):
                raise ValueError(f"--lift {args.lift}: series {args.series} of participant {args.participant} has "
                                 f"lifts 1..{len(lifts)}")
            lift = lifts[args.lift - 1]
            lp = lift_path_from_dataset(lift).subsample(args.step)
            targets = {"t_s": lp.t_s, "xyz": lp.midpoint_m, "true": lp.midpoint_m, "aperture": lp.aperture_m}
            wm = WorkspaceMap.load(args.map_file) if args.map_file else WorkspaceMap.fit_lifts(lifts)
            touch = lift.events.first_digit_touch_s
            if np.isfinite(touch):
                grasp = lift.midpoint_m[int(np.searchsorted(lift.eeg_t_s, touch))]
        else:
            targets = read_targets(args.targets)
            if args.map_file:
                wm = WorkspaceMap.load(args.map_file)
            elif args.frame == SOURCE_FRAME:
                pts = [targets["xyz"]] + ([targets["true"]] if targets["true"] is not None else [])
                wm = WorkspaceMap.fit(np.concatenate(pts), fitted_on=str(args.targets))
            else:
                wm = WorkspaceMap(source_min_m=(0, 0, 0), source_max_m=(1, 1, 1))  # unused for base-frame targets
        summary = replay(targets, wm, out=args.out, frame_id=args.frame, fps=args.fps, width=args.width,
                         height=args.height, lead_s=args.lead_s, stills=args.stills, grasp_point_m=grasp)
    except (OSError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    summary["tracking_plot"] = str(plot_tracking(summary, args.out.with_name(f"{args.out.stem}_tracking.png")))
    summary.pop("map")
    summary.pop("traces")
    print(json.dumps(summary, indent=2))
    print(f"\n{summary['frames']} frames -> {summary['clip']}; tracking RMS {summary['tracking_rms_m'] * 100:.2f} cm, "
          f"max {summary['tracking_max_m'] * 100:.2f} cm; peak joint speed {summary['max_joint_speed_ratio']:.2f} of the limit")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
