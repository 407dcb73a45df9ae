"""Offscreen rendering of the scene with the target, recorded and end-effector paths drawn in.

Without a GPU, set ``MUJOCO_GL=osmesa`` and ``PYOPENGL_PLATFORM=osmesa`` before MuJoCo is imported
(scripts/env.sh does). :class:`SceneRenderer` wraps ``mujoco.Renderer`` and draws each path over the
frame, projected through the camera (green: target, as decoded; blue: recorded hand, mapped the same
way; red: end effector), with a legend; drawing the paths as 3-D geoms instead costs about 2 s per frame
in software rendering. :class:`ClipWriter` writes frames to an MP4 (H.264 via
imageio-ffmpeg) or a GIF, chosen by the file's suffix. Close both explicitly (or use them as context
managers): a renderer left open raises at interpreter exit.
"""
from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

import mujoco
import numpy as np

#: Path colours (RGBA) and labels.
PATH_STYLE = {
    "target": ((0.10, 0.85, 0.25, 1.0), "target (decoded)"),
    "true": ((0.20, 0.45, 1.00, 1.0), "recorded hand"),
    "ee": ((0.95, 0.15, 0.15, 1.0), "end effector"),
}


class SceneRenderer:
    """Draws the scene from the ``workspace`` camera with paths.

    Parameters
    ----------
    model : mujoco.MjModel
    width, height : int
        Frame size, pixels (at most the model's offscreen buffer, 1280 x 960 for the project's scene).
    camera : str
        Camera name.
    max_path_segments : int
        Each path is decimated to at most this many segments.
    legend : bool
        Draw a legend and the time in the frame's corner.
    label : str
        Text drawn at the frame's top right (what drives the arm, e.g. 'target: decoder + copilot'; the
        attribute may change between frames, e.g. to the lift's outcome); '' = none.
    """

    def __init__(self, model: mujoco.MjModel, width: int = 640, height: int = 480, camera: str = "workspace",
                 max_path_segments: int = 600, legend: bool = True, label: str = ""):
        if int(width) < 16 or int(height) < 16:
            raise ValueError(f"frame size must be at least 16 x 16 pixels, got {width} x {height}")
        if int(width) > model.vis.global_.offwidth or int(height) > model.vis.global_.offheight:
            raise ValueError(f"frame {width} x {height} exceeds the model's offscreen buffer "
                             f"{model.vis.global_.offwidth} x {model.vis.global_.offheight}")
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
            raise ValueError(f"camera {camera!r} is not in the model")
        self.model = model
        self.width, self.height = int(width), int(height)
        self.camera = camera
        self.max_path_segments = int(max_path_segments)
        self.legend = bool(legend)
        self.label = str(label)
        self._renderer = mujoco.Renderer(model, self.height, self.width, max_geom=10000)
        self._font = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        """Release the OpenGL context (idempotent)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def render(self, data: mujoco.MjData, paths: dict | None = None, time_s: float | None = None) -> np.ndarray:
        """One frame.

        Parameters
        ----------
        data : mujoco.MjData
            The state to draw.
        paths : dict, optional
            ``{'target'|'true'|'ee': (N, 3) or (N, 4) array}`` of points in ``panda_link0`` (m); an (N, 4)
            array's first column (time) is ignored.
        time_s : float, optional
            Shown in the legend.

        Returns
        -------
        ndarray of uint8, shape (height, width, 3)
        """
        if self._renderer is None:
            raise RuntimeError("SceneRenderer is closed")
        r = self._renderer
        r.update_scene(data, camera=self.camera)
        frame = r.render().copy()
        # end effector first, the target last (on top)
        drawn = [k for k in ("ee", "true", "target") if paths and paths.get(k) is not None and len(paths[k]) >= 2]
        if drawn or self.legend or self.label:
            frame = self._overlay(frame, data, {k: paths[k] for k in drawn}, time_s)
        return frame

    def project(self, data: mujoco.MjData, points_m) -> np.ndarray:
        """Pixel coordinates (u right, v down) of world points (N, 3) in the camera; NaN behind it."""
        cam = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, self.camera)
        pos = data.cam_xpos[cam]
        R = data.cam_xmat[cam].reshape(3, 3)
        p = (np.asarray(points_m, float) - pos) @ R  # camera frame: x right, y up, looking along -z
        f = 0.5 * self.height / np.tan(np.radians(self.model.cam_fovy[cam]) / 2)
        depth = -p[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.column_stack([0.5 * self.width + f * p[:, 0] / depth, 0.5 * self.height - f * p[:, 1] / depth])
        uv[depth <= 1e-6] = np.nan
        return uv

    def _overlay(self, frame: np.ndarray, data, paths: dict, time_s) -> np.ndarray:
        """Paths drawn over the frame (projected, not occluded), then the legend."""
        from PIL import Image, ImageDraw

        img = Image.fromarray(frame)
        draw = ImageDraw.Draw(img)
        width = max(1, int(round(self.height / 240)))
        for name, pts in paths.items():
            pts = np.asarray(pts, float)[:, -3:]
            pts = pts[np.all(np.isfinite(pts), axis=1)]
            if len(pts) > self.max_path_segments + 1:
                idx = np.linspace(0, len(pts) - 1, self.max_path_segments + 1).round().astype(int)
                pts = pts[idx]
            uv = self.project(data, pts)
            uv = uv[np.all(np.isfinite(uv), axis=1)]
            if len(uv) >= 2:
                col = tuple(int(255 * c) for c in PATH_STYLE[name][0][:3])
                draw.line([tuple(x) for x in uv], fill=col, width=width, joint="curve")
        if self.legend:
            self._draw_legend(draw, [k for k in PATH_STYLE if k in paths], time_s)
        if self.label:
            self._draw_label(draw)
        return np.asarray(img)

    def _load_font(self):
        from PIL import ImageFont

        if self._font is None:
            try:
                self._font = ImageFont.load_default(size=max(10, self.height // 32))
            except TypeError:  # older Pillow
                self._font = ImageFont.load_default()
        return self._font

    def _draw_label(self, draw) -> None:
        """The label at the top right, on a dark box so that it reads over any scene."""
        font = self._load_font()
        lh = max(12, self.height // 26)
        y = 6
        for line in self.label.split("\n"):
            x0, y0, x1, y1 = draw.textbbox((0, 0), line, font=font)
            x = self.width - 8 - (x1 - x0)
            draw.rectangle((x - 4, y - 2, self.width - 4, y + lh - 2), fill=(20, 20, 24))
            draw.text((x, y), line, fill=(255, 235, 120), font=font)
            y += lh

    def _draw_legend(self, draw, names, time_s) -> None:
        self._load_font()
        y = 6
        lh = max(12, self.height // 26)
        if time_s is not None:
            draw.text((8, y), f"t = {time_s:6.2f} s", fill=(255, 255, 255), font=self._font)
            y += lh
        for n in names:
            rgba, label = PATH_STYLE[n]
            col = tuple(int(255 * c) for c in rgba[:3])
            draw.rectangle((8, y + 3, 24, y + lh - 5), fill=col)
            draw.text((30, y), label, fill=(255, 255, 255), font=self._font)
            y += lh


class ClipWriter:
    """Writes frames to an MP4 (``.mp4``, H.264) or a GIF (``.gif``).

    Parameters
    ----------
    path : path-like
    fps : float
        Frames per second of the clip.
    """

    def __init__(self, path, fps: float = 30.0):
        import imageio.v2 as imageio

        self.path = Path(path)
        if not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be positive, got {fps!r}")
        suffix = self.path.suffix.lower()
        if suffix not in (".mp4", ".gif"):
            raise ValueError(f"clip {self.path} must end in .mp4 or .gif, got {suffix!r}")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fps = float(fps)
        if suffix == ".mp4":
            self._writer = imageio.get_writer(str(self.path), fps=self.fps, codec="libx264", quality=7,
                                              macro_block_size=8, pixelformat="yuv420p", ffmpeg_log_level="error")
        else:
            self._writer = imageio.get_writer(str(self.path), mode="I", duration=1000.0 / self.fps, loop=0)
        self.frames_written = 0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def append(self, frame: np.ndarray) -> None:
        """Add one (H, W, 3) uint8 frame."""
        if self._writer is None:
            raise RuntimeError(f"clip {self.path} is closed")
        self._writer.append_data(np.asarray(frame, np.uint8))
        self.frames_written += 1

    def close(self) -> None:
        """Finish the file (idempotent)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None


def save_png(path, frame: np.ndarray) -> Path:
    """Write one frame as a PNG; returns the path."""
    import imageio.v3 as iio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(str(path), np.asarray(frame, np.uint8))
    return path
