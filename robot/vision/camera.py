"""Camera sources: any OpenCV capture (device, URL, video file) or a synthetic camera.

Frames are BGR ``uint8`` images, optionally with a depth image (float32, m,
depth along the optical axis, 0 = no reading). Camera frame (OpenCV): x
right, y down, z forward. The camera sits on the base at ``mount`` (m, base
frame: x forward, y left, z up) looking straight ahead.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels (defaults: an Asus Xtion's RGB camera at 640 x 480)."""

    fx: float = 570.3
    fy: float = 570.3
    cx: float = 319.5
    cy: float = 239.5
    width: int = 640
    height: int = 480


@dataclass(frozen=True)
class Frame:
    """One camera frame."""

    image: np.ndarray
    depth: np.ndarray | None = None
    stamp: float = 0.0


@dataclass(frozen=True)
class RedSphere:
    """The target: a red ball (world position of its centre in m, radius in m, BGR colour)."""

    center: tuple[float, float, float] = (3.5, 0.6, 0.3)
    radius: float = 0.1
    color: tuple[int, int, int] = (30, 25, 200)


def base_to_camera(p_base: np.ndarray, mount: Sequence[float]) -> np.ndarray:
    """Point(s) in the base frame -> camera frame (x right, y down, z forward)."""
    d = np.asarray(p_base, dtype=float) - np.asarray(mount, dtype=float)
    return np.stack((-d[..., 1], -d[..., 2], d[..., 0]), axis=-1)


@dataclass
class SyntheticCamera:
    """Renders the red sphere seen from the robot's pose (exact ray casting) with image noise.

    Args:
        intrinsics: pinhole model.
        target: the sphere, or None for an empty scene.
        mount: camera position on the base, m.
        noise: standard deviation of the additive Gaussian image noise (grey levels).
        seed: noise seed.
        depth: also render the depth image.
    """

    intrinsics: Intrinsics = field(default_factory=Intrinsics)
    target: RedSphere | None = field(default_factory=RedSphere)
    mount: tuple[float, float, float] = (0.15, 0.0, 0.35)
    noise: float = 6.0
    seed: int = 0
    depth: bool = False

    def __post_init__(self) -> None:
        k = self.intrinsics
        u, v = np.meshgrid(np.arange(k.width, dtype=float), np.arange(k.height, dtype=float))
        self._rays = np.stack(((u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u)), axis=-1)
        self._rng = np.random.default_rng(self.seed)

    def render(self, pose: Sequence[float] = (0.0, 0.0, 0.0)) -> Frame:
        """Frame from base pose (x, y, phi) in the world (m, m, rad)."""
        k = self.intrinsics
        img = np.empty((k.height, k.width, 3), dtype=float)
        rows = np.linspace(0.0, 1.0, k.height)[:, None]
        img[..., 0] = 150 - 40 * rows  # grey-blue wall fading to a darker floor
        img[..., 1] = 140 - 40 * rows
        img[..., 2] = 125 - 40 * rows
        depth = np.zeros((k.height, k.width), dtype=np.float32)
        if self.target is not None:
            x, y, phi = pose
            c, s = math.cos(phi), math.sin(phi)
            dx, dy = self.target.center[0] - x, self.target.center[1] - y
            p_base = np.array([c * dx + s * dy, -s * dx + c * dy, self.target.center[2]])
            cc = base_to_camera(p_base, self.mount)
            d = self._rays
            dd = np.einsum("ijk,ijk->ij", d, d)
            dc = d @ cc
            disc = dc * dc - dd * (cc @ cc - self.target.radius**2)
            hit = (disc >= 0.0) & (cc[2] > self.target.radius)
            t = (dc - np.sqrt(np.maximum(disc, 0.0))) / dd
            hit &= t > 0
            if hit.any():
                normal = (t[..., None] * d - cc) / self.target.radius
                view = -d / np.sqrt(dd)[..., None]
                shade = 0.75 + 0.25 * np.clip(np.einsum("ijk,ijk->ij", normal, view), 0.0, 1.0)
                for ch in range(3):
                    img[..., ch] = np.where(hit, self.target.color[ch] * shade, img[..., ch])
                depth[hit] = t[hit]
        if self.noise > 0:
            img += self._rng.normal(0.0, self.noise, img.shape)
        image = np.clip(img, 0, 255).astype(np.uint8)
        return Frame(image, depth if self.depth else None)


class CaptureSource:
    """Frames from ``cv2.VideoCapture``: a device index (``"0"``), a URL or a video file."""

    def __init__(self, spec: str | int) -> None:
        arg: str | int = int(spec) if isinstance(spec, str) and spec.isdigit() else spec
        self.capture = cv2.VideoCapture(arg)
        if not self.capture.isOpened():
            raise OSError(f"cannot open camera/video {spec!r}")

    def read(self) -> Frame | None:
        """Next frame, or None at the end of a file / when the device gives nothing."""
        ok, image = self.capture.read()
        return Frame(image) if ok else None

    def close(self) -> None:
        self.capture.release()
