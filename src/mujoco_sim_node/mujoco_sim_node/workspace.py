"""The map from the dataset's tracker frame to the robot's base frame.

The WAY-EEG-GAL tracker gives hand positions in its own frame (``way_eeg_gal``, metres after the
reader's cm-to-m conversion); a human hand's reach does not sit in the Panda's workspace as it is. The
simulator maps each point with an affine map that sends the range the training kinematics cover
``[src_lo, src_hi]`` into a box ``[box_min, box_max]`` in ``panda_link0``:

    s = R_z(yaw) P p_source                          (signed axis permutation ``axes``, then a yaw)
    p_base[i] = c_box[i] + k[i] (s[i] - c_src[i])    (c: centres of the box and of the source range)

With ``uniform_scale`` (the default) one scale ``k = min_i (box width_i / source width_i)`` serves all
three axes, so a path keeps its shape and the whole range fits in the box; otherwise each axis fills its
box width. Either way the scale is capped at ``max_scale`` (default 1: a human reach is followed at its
own size, which the Panda's joint limits allow at 1x; a reach magnified further outruns them), and the
source centre goes to the box centre. ``axes`` such as ``("-y", "x", "z")`` (base x is minus the tracker's
y) turn the tracker's axes into the robot's, and ``yaw_rad`` turns them about the vertical; by default
:meth:`WorkspaceMap.fit` chooses the yaw that lays the reach's dominant horizontal direction along the
robot's y axis (``align_reach``), where the Panda moves fastest. The range is fitted with :meth:`WorkspaceMap.fit` from
percentiles of the training lifts' index, thumb and midpoint positions (robust to tracker outliers), or
given explicitly. Mapped points are clamped into the box (``clamp=True``), so an outlier never drives
the arm outside it.

The map is a plain JSON-able object (:meth:`to_dict`, :meth:`save`, :meth:`load`).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

SOURCE_FRAME = "way_eeg_gal"
TARGET_FRAME = "panda_link0"

#: Default box in panda_link0, m (x forward, y left, z up), centred in front of the base. The seed
#: authors used the same size shifted to the left (y 0.03-0.6 m); there, a lateral reach also swings
#: the radius from the base, and a 0.7 m/s reach asks joint 4 for 1.2x its velocity limit and joint 2
#: for 2x its acceleration limit, against 0.25x and 1.3x here (IK of a minimum-jerk lift, 500 Hz).
DEFAULT_BOX_MIN_M = (0.30, -0.285, 0.20)
DEFAULT_BOX_MAX_M = (0.70, 0.285, 0.55)

_AXES = {"x": 0, "y": 1, "z": 2}


def _vec3(value, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be 3 finite numbers (x, y, z in m), got {value!r}")
    return arr


def parse_axes(axes: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """Parse a signed axis permutation such as ``("-y", "x", "z")``.

    Parameters
    ----------
    axes : sequence of 3 str
        For base x, y, z: which source axis feeds it, optionally with a leading ``-``.

    Returns
    -------
    index : ndarray of int, shape (3,)
        Source axis index for each base axis.
    sign : ndarray of float, shape (3,)
        +1 or -1 for each base axis.
    """
    axes = list(axes)
    if len(axes) != 3:
        raise ValueError(f"axes must name 3 source axes (e.g. ['x', 'y', 'z']), got {axes!r}")
    index, sign = [], []
    for a in axes:
        s = str(a).strip().lower()
        neg = s.startswith("-")
        s = s.lstrip("+-")
        if s not in _AXES:
            raise ValueError(f"axes entry {a!r} is not one of x, y, z (optionally signed, e.g. '-y')")
        index.append(_AXES[s])
        sign.append(-1.0 if neg else 1.0)
    if sorted(index) != [0, 1, 2]:
        raise ValueError(f"axes {axes!r} must use each of x, y, z exactly once")
    return np.array(index), np.array(sign)


def aligned_rotation(axes: Sequence[str], yaw_rad: float) -> np.ndarray:
    """The rotation ``R_z(yaw) P`` from source coordinates to aligned ones (3x3).

    Parameters
    ----------
    axes : sequence of 3 str
        Signed axis permutation P (see :func:`parse_axes`).
    yaw_rad : float
        Rotation about z applied after P, rad.
    """
    idx, sign = parse_axes(axes)
    P = np.zeros((3, 3))
    P[np.arange(3), idx] = sign
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return Rz @ P


@dataclass
class WorkspaceMap:
    """Affine map from ``way_eeg_gal`` (m) to a box in ``panda_link0`` (m); see the module docstring.

    Parameters
    ----------
    source_min_m, source_max_m : array-like, shape (3,)
        Range of the aligned source coordinates ``s = R_z(yaw) P p`` that goes into the box, m (with the
        defaults ``axes`` and ``yaw_rad``, simply the tracker's own coordinates).
    box_min_m, box_max_m : array-like, shape (3,)
        The box in the base frame, m.
    axes : sequence of 3 str
        Signed axis permutation P (see :func:`parse_axes`); default identity.
    yaw_rad : float
        Rotation about z applied after ``axes``, rad (``fit(align_reach=True)`` chooses it).
    uniform_scale : bool
        One scale for all axes (shape-preserving, the default) instead of one per axis.
    max_scale : float
        Largest scale (base metres per source metre). At 1 (the default) a human reach is followed at
        its own size: the Panda's joint velocity and acceleration limits let it keep up with a
        0.7 m/s reach at 1x, not with one magnified further.
    clamp : bool
        Clamp mapped points into the box.
    """

    source_min_m: np.ndarray
    source_max_m: np.ndarray
    box_min_m: np.ndarray = field(default_factory=lambda: np.array(DEFAULT_BOX_MIN_M))
    box_max_m: np.ndarray = field(default_factory=lambda: np.array(DEFAULT_BOX_MAX_M))
    axes: tuple[str, str, str] = ("x", "y", "z")
    yaw_rad: float = 0.0
    uniform_scale: bool = True
    max_scale: float = 1.0
    clamp: bool = True
    fitted_on: str = ""

    def __post_init__(self):
        self.source_min_m = _vec3(self.source_min_m, "source_min_m")
        self.source_max_m = _vec3(self.source_max_m, "source_max_m")
        self.box_min_m = _vec3(self.box_min_m, "box_min_m")
        self.box_max_m = _vec3(self.box_max_m, "box_max_m")
        if np.any(self.source_max_m - self.source_min_m < 1e-6):
            raise ValueError(f"source range must have a positive width on every axis: source_min_m "
                             f"{self.source_min_m.tolist()} source_max_m {self.source_max_m.tolist()}")
        if np.any(self.box_max_m - self.box_min_m < 0):
            raise ValueError(f"box_max_m {self.box_max_m.tolist()} must be >= box_min_m "
                             f"{self.box_min_m.tolist()} on every axis")
        self.axes = tuple(str(a) for a in self.axes)
        if not np.isfinite(self.yaw_rad):
            raise ValueError(f"yaw_rad must be finite, got {self.yaw_rad!r}")
        self.yaw_rad = float(self.yaw_rad)
        # s = R P p: the aligned source point; source_min_m/source_max_m are its range
        self._R = aligned_rotation(self.axes, self.yaw_rad)
        lo, hi = self.source_min_m, self.source_max_m
        if not (np.isfinite(self.max_scale) and self.max_scale > 0):
            raise ValueError(f"max_scale must be a positive number, got {self.max_scale!r}")
        ratio = (self.box_max_m - self.box_min_m) / (hi - lo)
        scale = np.full(3, ratio.min()) if self.uniform_scale else ratio
        scale = np.minimum(scale, self.max_scale)
        # the source range's centre goes to the box's centre (a range that fills the box fills it exactly)
        offset = 0.5 * (self.box_min_m + self.box_max_m) - scale * 0.5 * (lo + hi)
        self._scale = scale
        self._A = scale[:, None] * self._R
        self._b = offset

    @property
    def linear(self) -> np.ndarray:
        """The 3x3 linear part A of ``p_base = A p_source + b``."""
        return self._A.copy()

    @property
    def offset_m(self) -> np.ndarray:
        """The offset b of ``p_base = A p_source + b``, m."""
        return self._b.copy()

    @property
    def scale(self) -> np.ndarray:
        """Scale per base axis (base metres per source metre)."""
        return self._scale.copy()

    def apply(self, points_m) -> tuple[np.ndarray, np.ndarray]:
        """Map source points into the base frame.

        Parameters
        ----------
        points_m : array-like, shape (3,) or (N, 3)
            Points in ``way_eeg_gal``, m.

        Returns
        -------
        mapped_m : ndarray, same shape
            Points in ``panda_link0``, m (clamped into the box when ``clamp``).
        clamped : ndarray of bool, shape () or (N,)
            True where clamping moved the point.
        """
        p = np.asarray(points_m, dtype=float)
        if p.shape[-1] != 3:
            raise ValueError(f"points_m must have 3 coordinates in its last axis, got shape {p.shape}")
        q = p @ self._A.T + self._b
        if not self.clamp:
            return q, np.zeros(q.shape[:-1], dtype=bool)
        qc = np.clip(q, self.box_min_m, self.box_max_m)
        return qc, np.any(np.abs(qc - q) > 1e-12, axis=-1)

    def inverse(self, points_m) -> np.ndarray:
        """Map base-frame points (m) back to ``way_eeg_gal`` (m), ignoring clamping."""
        p = np.asarray(points_m, dtype=float)
        return (p - self._b) @ np.linalg.inv(self._A).T

    # --- construction -------------------------------------------------------------------------
    @classmethod
    def fit(cls, points_m, *, box_min_m=DEFAULT_BOX_MIN_M, box_max_m=DEFAULT_BOX_MAX_M,
            percentiles=(0.5, 99.5), margin_fraction: float = 0.0, axes=("x", "y", "z"),
            align_reach: bool = True, uniform_scale: bool = True, max_scale: float = 1.0,
            clamp: bool = True, fitted_on: str = "") -> "WorkspaceMap":
        """Fit the source range to the points the training kinematics cover.

        Parameters
        ----------
        points_m : array-like, shape (N, 3)
            Training positions in ``way_eeg_gal`` (e.g. index, thumb and midpoint of the training lifts), m.
        box_min_m, box_max_m : array-like, shape (3,)
            The box in ``panda_link0``, m.
        percentiles : (float, float)
            Lower and upper percentile of the points taken as the range (robust to tracker outliers).
        margin_fraction : float
            Widen the range by this fraction of its width on each side (>= 0).
        align_reach : bool
            Turn the points' dominant horizontal direction (first principal component of x, y after
            ``axes``) onto the robot's y axis, so a reach sweeps the base joint, the Panda's fastest
            way across its workspace (a forward reach at human speed needs the elbow to move faster than
            its 2.175 rad/s). The direction's sign is chosen so that its largest component is positive.
        axes, uniform_scale, max_scale, clamp, fitted_on
            As in :class:`WorkspaceMap`; ``fitted_on`` records what the range came from.
        """
        pts = np.asarray(points_m, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 2:
            raise ValueError(f"points_m must be an (N >= 2, 3) array of positions in m, got shape {pts.shape}")
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if pts.shape[0] < 2:
            raise ValueError("points_m holds fewer than 2 finite points: cannot fit a workspace map")
        lo_p, hi_p = percentiles
        if not 0.0 <= lo_p < hi_p <= 100.0:
            raise ValueError(f"percentiles must satisfy 0 <= lower < upper <= 100, got {percentiles!r}")
        if margin_fraction < 0:
            raise ValueError(f"margin_fraction must be >= 0, got {margin_fraction}")
        yaw = 0.0
        if align_reach:
            P = aligned_rotation(axes, 0.0)
            xy = (pts @ P.T)[:, :2]
            xy = xy - xy.mean(axis=0)
            _, _, vt = np.linalg.svd(xy, full_matrices=False)
            u = vt[0] * np.sign(vt[0][np.argmax(np.abs(vt[0]))])
            yaw = float(np.pi / 2 - np.arctan2(u[1], u[0]))  # rotate u onto +y
            yaw = float(np.arctan2(np.sin(yaw), np.cos(yaw)))
        s_pts = pts @ aligned_rotation(axes, yaw).T
        lo = np.percentile(s_pts, lo_p, axis=0)
        hi = np.percentile(s_pts, hi_p, axis=0)
        width = np.maximum(hi - lo, 1e-3)  # a flat axis still gets a 1 mm range
        lo, hi = lo - margin_fraction * width, lo + width + margin_fraction * width
        return cls(source_min_m=lo, source_max_m=hi, box_min_m=box_min_m, box_max_m=box_max_m,
                   axes=tuple(axes), yaw_rad=yaw, uniform_scale=uniform_scale, max_scale=max_scale, clamp=clamp,
                   fitted_on=fitted_on or f"{pts.shape[0]} points, percentiles {lo_p}-{hi_p}")

    @classmethod
    def fit_lifts(cls, lifts, **kwargs) -> "WorkspaceMap":
        """Fit on dataset lifts (objects with ``index_m``, ``thumb_m``, ``midpoint_m`` arrays, shape (n, 3))."""
        lifts = list(lifts)
        if not lifts:
            raise ValueError("fit_lifts needs at least one lift")
        pts = np.concatenate([np.concatenate([lf.index_m, lf.thumb_m, lf.midpoint_m]) for lf in lifts])
        names = sorted({f"P{lf.participant}S{lf.series}" for lf in lifts})
        kwargs.setdefault("fitted_on", f"{len(lifts)} lifts of {','.join(names)}")
        return cls.fit(pts, **kwargs)

    def to_dict(self) -> dict:
        """JSON-able description (what :meth:`from_dict` reads)."""
        return {"source_frame": SOURCE_FRAME, "target_frame": TARGET_FRAME,
                "source_min_m": self.source_min_m.tolist(), "source_max_m": self.source_max_m.tolist(),
                "box_min_m": self.box_min_m.tolist(), "box_max_m": self.box_max_m.tolist(),
                "axes": list(self.axes), "yaw_rad": self.yaw_rad, "uniform_scale": bool(self.uniform_scale),
                "max_scale": float(self.max_scale),
                "clamp": bool(self.clamp), "fitted_on": self.fitted_on,
                "linear": self._A.tolist(), "offset_m": self._b.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "WorkspaceMap":
        """Rebuild a map from :meth:`to_dict` output."""
        missing = [k for k in ("source_min_m", "source_max_m") if k not in d]
        if missing:
            raise ValueError(f"workspace map is missing {missing}; expected keys source_min_m, "
                             "source_max_m and optionally box_min_m, box_max_m, axes, uniform_scale, clamp")
        return cls(source_min_m=d["source_min_m"], source_max_m=d["source_max_m"],
                   box_min_m=d.get("box_min_m", DEFAULT_BOX_MIN_M), box_max_m=d.get("box_max_m", DEFAULT_BOX_MAX_M),
                   axes=tuple(d.get("axes", ("x", "y", "z"))), yaw_rad=float(d.get("yaw_rad", 0.0)),
                   uniform_scale=bool(d.get("uniform_scale", True)),
                   max_scale=float(d.get("max_scale", 1.0)),
                   clamp=bool(d.get("clamp", True)), fitted_on=str(d.get("fitted_on", "")))

    def save(self, path) -> Path:
        """Write the map as JSON; returns the path."""
        path = Path(path)
        path.write_text(json.dumps(self.to_dict(), indent=2))
        return path

    @classmethod
    def load(cls, path) -> "WorkspaceMap":
        """Read a map written by :meth:`save`."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"workspace map file {path} does not exist")
        try:
            d = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise ValueError(f"workspace map file {path} is not valid JSON: {e}") from None
        return cls.from_dict(d)
