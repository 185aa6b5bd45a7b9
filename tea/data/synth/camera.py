"""The front camera: a pinhole with square pixels, mounted ``height`` m above flat ground, pitched down.

World frame: x east, y north, z up (metres). A pose is (x, y, heading) with heading in radians,
counter-clockwise from +x. Camera frame: x right, y down, z along the optical axis.

Why the pitch: a robot dog's head camera looks slightly down; 8 degrees puts the horizon at row ~142 of 360,
so the ground fills ~60 % of the frame and the alarming zone (bottom 10 % of the image) sees the ground
0.42-0.52 m ahead of the lens, i.e. the robot's next step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class Camera:
    width: int = 640
    height_px: int = 360
    hfov_deg: float = 100.0
    mount_height: float = 0.38  # metres above the ground
    pitch_deg: float = 8.0  # downward tilt of the optical axis
    near: float = 0.05  # near clipping plane (m, along the optical axis)

    @property
    def fx(self) -> float:
        return (self.width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def fy(self) -> float:
        return self.fx  # square pixels

    @property
    def cx(self) -> float:
        return self.width / 2.0

    @property
    def cy(self) -> float:
        return self.height_px / 2.0

    @property
    def vfov_deg(self) -> float:
        return math.degrees(2.0 * math.atan(self.cy / self.fy))

    @property
    def pitch(self) -> float:
        return math.radians(self.pitch_deg)

    @property
    def horizon_row(self) -> float:
        """Image row (continuous, pixel-centre coordinates) of the horizon."""
        return self.cy - self.fy * math.tan(self.pitch)

    def elevation_row(self, elev: float) -> float:
        """Row of a direction ``elev`` radians above the horizontal (far away)."""
        return self.cy - self.fy * math.tan(elev + self.pitch)

    # ------------------------------------------------------------------ world -> image

    def to_camera(self, pts: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
        """World points (n, 3) -> camera coordinates (n, 3) [x right, y down, z optical axis]."""
        x, y, th = pose
        c, s = math.cos(th), math.sin(th)
        dx = pts[:, 0] - x
        dy = pts[:, 1] - y
        dz = pts[:, 2] - self.mount_height
        fwd = dx * c + dy * s
        right = dx * s - dy * c
        down = -dz
        cp, sp = math.cos(self.pitch), math.sin(self.pitch)
        zc = fwd * cp + down * sp
        yc = -fwd * sp + down * cp
        return np.stack([right, yc, zc], axis=1)

    def project_camera(self, pc: np.ndarray) -> np.ndarray:
        """Camera coordinates (n, 3) with z > 0 -> pixel coordinates (n, 2) (u right, v down)."""
        z = pc[:, 2]
        return np.stack([self.cx + self.fx * pc[:, 0] / z, self.cy + self.fy * pc[:, 1] / z], axis=1)

    # ------------------------------------------------------------------ image -> ground

    @cached_property
    def ground_offsets(self) -> tuple[np.ndarray, np.ndarray, int]:
        """For each pixel row >= ``first_row``: the ground point it sees as (forward, lateral-right) metres.

        Pose-independent, computed once: world = C + fwd * f + lat * r. Returns (fwd, lat, first_row)
        with arrays of shape (h - first_row, w), float32, at pixel centres.
        """
        first = int(math.floor(self.horizon_row)) + 2  # skip the two rows that see the ground at infinity
        v = np.arange(first, self.height_px, dtype=np.float64)[:, None] + 0.5
        u = np.arange(self.width, dtype=np.float64)[None, :] + 0.5
        xn = (u - self.cx) / self.fx
        yn = (v - self.cy) / self.fy
        cp, sp = math.cos(self.pitch), math.sin(self.pitch)
        a = cp - yn * sp  # forward component of the ray
        b = sp + yn * cp  # downward component of the ray
        t = self.mount_height / b
        fwd = np.broadcast_to(t * a, (v.shape[0], self.width))
        lat = t * xn
        return fwd.astype(np.float32), lat.astype(np.float32), first

    @cached_property
    def column_azimuth(self) -> np.ndarray:
        """Per-column horizontal angle to the optical axis (radians, positive to the left)."""
        u = np.arange(self.width, dtype=np.float64) + 0.5
        return -np.arctan((u - self.cx) / self.fx)

    def to_dict(self) -> dict:
        return {
            "width": self.width,
            "height": self.height_px,
            "hfov_deg": self.hfov_deg,
            "vfov_deg": round(self.vfov_deg, 3),
            "fx": round(self.fx, 4),
            "fy": round(self.fy, 4),
            "cx": self.cx,
            "cy": self.cy,
            "mount_height_m": self.mount_height,
            "pitch_down_deg": self.pitch_deg,
            "horizon_row": round(self.horizon_row, 3),
        }
