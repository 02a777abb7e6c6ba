"""Red-object segmentation -> bearing and distance.

HSV threshold with the two hue bands of red (OpenCV hue 0-10 and 170-180),
opening then closing, the largest external contour. Bearing from the
centroid's ray; distance from the known object radius (the silhouette of a
sphere of angular radius alpha seen at angle gamma off the optical axis has
area ``pi f^2 alpha^2 / cos^3 gamma``), or from a depth image (median depth
near the centroid, plus the radius). No usable blob -> :class:`TargetLost`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from robot.vision.camera import Frame, Intrinsics


@dataclass(frozen=True)
class Detection:
    """Where the object is, seen from the camera.

    ``bearing``: rad, + to the left of the optical axis (about the vertical);
    ``distance``: m, camera to object centre (3-D); ``range``: its horizontal part;
    ``position``: object centre in camera-aligned base axes (x forward, y left, z up), m.
    """

    bearing: float
    distance: float
    range: float
    position: tuple[float, float, float]
    pixel: tuple[float, float]
    area_px: float
    method: str


@dataclass(frozen=True)
class TargetLost:
    """No object in the frame (the reason says why)."""

    reason: str


@dataclass(frozen=True)
class RedDetector:
    """Parameters of the segmentation."""

    intrinsics: Intrinsics = field(default_factory=Intrinsics)
    object_radius: float = 0.1
    """m"""
    min_saturation: int = 110
    min_value: int = 60
    min_area_px: float = 30.0

    def mask(self, image: np.ndarray) -> np.ndarray:
        """Binary mask of red pixels after morphology."""
        hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
        lo = cv2.inRange(hsv, (0, self.min_saturation, self.min_value), (10, 255, 255))
        hi = cv2.inRange(hsv, (170, self.min_saturation, self.min_value), (180, 255, 255))
        m = cv2.bitwise_or(lo, hi)
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3)))
        return cv2.morphologyEx(m, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5)))

    def detect(self, frame: Frame | np.ndarray) -> Detection | TargetLost:
        """Detection of the largest red blob, or TargetLost."""
        if isinstance(frame, np.ndarray):
            frame = Frame(frame)
        image = frame.image
        if image is None or image.ndim != 3 or image.size == 0:
            return TargetLost("no image")
        m = self.mask(image)
        contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        if not contours:
            return TargetLost("no red object in view")
        blob = max(contours, key=cv2.contourArea)
        filled = np.zeros_like(m)
        cv2.drawContours(filled, [blob], -1, 255, thickness=cv2.FILLED)
        filled &= m
        area = float(np.count_nonzero(filled))
        if area < self.min_area_px:
            return TargetLost(f"red blob too small ({area:.0f} px)")
        mom = cv2.moments(filled, binaryImage=True)
        u, v = mom["m10"] / mom["m00"], mom["m01"] / mom["m00"]
        k = self.intrinsics
        ray = np.array([(u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0])
        ray /= np.linalg.norm(ray)
        method = "size"
        dist = None
        if frame.depth is not None:
            dist = self._depth_distance(frame.depth, filled, u, v, area, ray)
            method = "depth" if dist is not None else method
        if dist is None:
            f = math.sqrt(k.fx * k.fy)
            alpha = math.atan(math.sqrt(area * ray[2] ** 3 / math.pi) / f)
            dist = self.object_radius / math.sin(alpha)
        x, y, z = dist * ray[2], -dist * ray[0], -dist * ray[1]
        return Detection(math.atan2(y, x), dist, math.hypot(x, y), (x, y, z), (u, v), area, method)

    def _depth_distance(self, depth: np.ndarray, blob: np.ndarray, u: float, v: float, area: float,
                        ray: np.ndarray) -> float | None:
        r = max(1.0, math.sqrt(area / math.pi) / 3.0)
        h, w = depth.shape
        ys, xs = np.ogrid[:h, :w]
        near = ((xs - u) ** 2 + (ys - v) ** 2 <= r * r) & (blob > 0) & (depth > 0)
        if not near.any():
            return None
        return float(np.median(depth[near])) / float(ray[2]) + self.object_radius
