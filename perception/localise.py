"""Where the task's objects are: a pixel in the camera image → a point in the robot's world frame.

A leaf of the question tree lists the objects its task is laid out from (:class:`perception.tree.Locate`,
one per arm). Each backend finds each one's **pixel** in its own way (the scene oracle projects the
simulator's ground truth; ``simcnn`` has a keypoint head trained on projected ground truth; Molmo
points at the object), and this module turns the pixel into the point the controller lays the task
out from: the object's **footprint centre** (x, y at its centre, z the table top under it), in the
world frame of the camera pose that came with the frame.

* The camera (:class:`CameraView`) is the colour image's pinhole intrinsics and the optical frame's
  pose in the world, both from the aligned depth frame (``depth_image_t``: the sim bridge's render,
  or a camera driver's intrinsics and the pose from the robot model and the measured joints), plus
  that frame's depth.
* The table height under the object comes from the depth around the pixel (the fullest height band
  of a wide window: the table top, not the object, a plate or a dome on it); without depth, a given
  height.
* ``simcnn`` predicts the pixel of the footprint centre itself, so the point is the pixel's ray
  through that height (:meth:`CameraView.on_plane`): exact up to the pixel's error, whatever the
  object hides. A pointing VLM's pixel lies on the object's visible surface: its depth gives the
  surface point, whose x, y stand in for the centre (biased toward the camera by up to the object's
  radius; its uncertainty says so).
* The object's top (``top_height``) is the highest depth point within a few centimetres of the
  footprint centre, where depth is given.

Everything here is pure (numpy on arrays); the backends and the node do the I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np

from lcm_types import depth_image_t, object_estimate_t
from perception.tree import Locate
from runtime.depth_image import Pinhole, decode_depth, quat_to_matrix
from runtime.scene_description import SceneDescription, SceneObject

__all__ = [
    "ROLE_TARGET",
    "CameraView",
    "Localisation",
    "ObjectEstimate",
    "describe_missing",
    "from_footprint_pixel",
    "from_surface_pixel",
    "oracle_pick",
]

ROLE_TARGET: Final = "target"
_TABLE_WINDOW_PX: Final = 0.25  # table-height window half size, as a fraction of the image width
_TABLE_BIN_M: Final = 0.004  # [m] height bins of the table search
_TABLE_MIN_SHARE: Final = 0.10  # the table band holds at least this share of the window's points
_TOP_RADIUS_M: Final = 0.03  # [m] points this close (horizontally) to the footprint centre count for the top
_TOP_MAX_M: Final = 0.35  # [m] and at most this far above the table
_TOP_GAP_M: Final = 0.015  # [m] a height gap this large ends the object (a hand hovering above it is not its top)


@dataclass(frozen=True)
class ObjectEstimate:
    """One object's estimate (what ``object_estimate_t`` carries; see its .lcm for the fields)."""

    arm: int
    object: str
    position: tuple[float, float, float]
    pixel: tuple[float, float]
    confidence: float
    uncertainty: float
    method: str
    is_oracle: bool = False
    top_height: float = math.nan
    role: str = ROLE_TARGET

    def to_message(self) -> object_estimate_t:
        """The ``object_estimate_t``."""
        m = object_estimate_t()
        m.arm, m.role, m.object = int(self.arm), self.role, self.object
        m.position = [float(v) for v in self.position]
        m.top_height = float(self.top_height)
        m.pixel = [float(v) for v in self.pixel]
        m.confidence, m.uncertainty = float(self.confidence), float(self.uncertainty)
        m.method, m.is_oracle = self.method, bool(self.is_oracle)
        return m


@dataclass(frozen=True)
class Localisation:
    """A backend's answer for a leaf's objects: the estimates found and why any is missing."""

    estimates: tuple[ObjectEstimate, ...] = ()
    reason: str = ""


@dataclass(frozen=True)
class CameraView:
    """The colour camera of one frame: size, intrinsics, optical-frame pose (world), and its aligned depth.

    Attributes:
        width, height: [px] the colour image's.
        pinhole: its intrinsics (pixel centres at integer coordinates).
        position: [m] optical-frame origin in the world, (3,).
        rotation: world-from-optical rotation (3, 3) (optical: x right, y down, z forward).
        depth: [m] planar depth per pixel (height, width), NaN where none; None: no depth frame.
    """

    width: int
    height: int
    pinhole: Pinhole
    position: np.ndarray
    rotation: np.ndarray
    depth: np.ndarray | None = None

    @classmethod
    def from_depth_message(cls, msg: depth_image_t, *, with_depth: bool = True) -> CameraView:
        """The view a ``depth_image_t`` describes (its depth decoded unless ``with_depth`` is false).

        Raises:
            ValueError: a malformed frame (size, scale, pose) or a distortion this code does not undo.
        """
        if msg.distortion_model != depth_image_t.DISTORTION_NONE and any(msg.distortion):
            raise ValueError(f"depth frame {msg.seq}: distortion model {msg.distortion_model} is not undone here")
        q = np.asarray(msg.camera_quaternion, dtype=float)
        pos = np.asarray(msg.camera_position, dtype=float)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(pos)) and np.linalg.norm(q) > 1e-6):
            raise ValueError(f"depth frame {msg.seq}: camera pose is not finite")
        if not all(math.isfinite(v) and v > 0 for v in (msg.fx, msg.fy)):
            raise ValueError(f"depth frame {msg.seq}: focal lengths must be positive")
        return cls(int(msg.width), int(msg.height), Pinhole(msg.fx, msg.fy, msg.cx, msg.cy), pos, quat_to_matrix(q),
                   decode_depth(msg) if with_depth else None)

    def project(self, points_world: np.ndarray) -> np.ndarray:
        """Pixels (u, v) of world points, shape (..., 2); NaN for points behind the camera."""
        p = (np.asarray(points_world, dtype=float) - self.position) @ self.rotation
        z = np.where(p[..., 2] > 1e-6, p[..., 2], np.nan)
        return np.stack([self.pinhole.fx * p[..., 0] / z + self.pinhole.cx,
                         self.pinhole.fy * p[..., 1] / z + self.pinhole.cy], axis=-1)

    def ray(self, u: float, v: float) -> np.ndarray:
        """World direction (3,) of the ray through pixel (u, v) (not normalised: its optical z is 1)."""
        d = np.array([(u - self.pinhole.cx) / self.pinhole.fx, (v - self.pinhole.cy) / self.pinhole.fy, 1.0])
        return self.rotation @ d

    def on_plane(self, u: float, v: float, z_world: float) -> np.ndarray | None:
        """Where the ray through (u, v) meets the horizontal plane at ``z_world`` [m]; None: it does not (ahead)."""
        d = self.ray(u, v)
        if abs(d[2]) < 1e-9:
            return None
        t = (z_world - self.position[2]) / d[2]
        return None if t <= 0 else self.position + t * d

    def in_image(self, u: float, v: float) -> bool:
        """(u, v) lies on the image (pixel centres 0 … width − 1, 0 … height − 1, half a pixel around)."""
        return -0.5 <= u < self.width - 0.5 and -0.5 <= v < self.height - 0.5

    def _points(self, u0: int, u1: int, v0: int, v1: int) -> np.ndarray:
        """World points (n, 3) of the valid depth pixels in columns u0:u1, rows v0:v1 (clipped to the image)."""
        if self.depth is None:
            return np.zeros((0, 3))
        u0, u1 = max(0, u0), min(self.width, u1)
        v0, v1 = max(0, v0), min(self.height, v1)
        if u0 >= u1 or v0 >= v1:
            return np.zeros((0, 3))
        z = self.depth[v0:v1, u0:u1].astype(np.float64)
        vv, uu = np.mgrid[v0:v1, u0:u1]
        ok = np.isfinite(z)
        z, uu, vv = z[ok], uu[ok], vv[ok]
        p = np.stack([(uu - self.pinhole.cx) * z / self.pinhole.fx, (vv - self.pinhole.cy) * z / self.pinhole.fy, z], axis=-1)
        return p @ self.rotation.T + self.position

    def surface_point(self, u: float, v: float) -> np.ndarray | None:
        """The depth's world point at pixel (u, v) (median of its 3 x 3 neighbours); None without depth there."""
        iu, iv = round(u), round(v)
        pts = self._points(iu - 1, iu + 2, iv - 1, iv + 2)
        return None if len(pts) == 0 else np.median(pts, axis=0)

    def table_height(self, u: float, v: float) -> float:
        """[m] world z of the table around pixel (u, v) from the depth, NaN without enough depth.

        The heights of a window of ``_TABLE_WINDOW_PX`` × the image width around the pixel are
        binned; the table is the fullest band (two bins): the largest flat surface there. An object,
        a plate, a cushion or a curved dome covers less of the window or spreads over many heights.
        """
        half = max(4, round(_TABLE_WINDOW_PX * self.width))
        pts = self._points(round(u) - half, round(u) + half + 1, round(v) - half, round(v) + half + 1)
        if len(pts) < 20:
            return math.nan
        z = pts[:, 2]
        lo, hi = float(np.percentile(z, 1)), float(np.percentile(z, 99))
        edges = np.arange(lo, hi + 2 * _TABLE_BIN_M, _TABLE_BIN_M)
        counts, edges = np.histogram(z, bins=edges)
        pairs = counts[:-1] + counts[1:] if len(counts) > 1 else counts
        i = int(np.argmax(pairs))
        if pairs[i] < _TABLE_MIN_SHARE * len(z):
            return math.nan
        band = z[(z >= edges[i]) & (z < edges[min(i + 2, len(edges) - 1)])]
        return float(np.median(band))

    def top_height(self, footprint: np.ndarray) -> float:
        """[m] world z of the object's top over the footprint centre, NaN without depth there: of the depth
        points within ``_TOP_RADIUS_M`` of it (horizontally), the highest reached from the lowest one up without a
        height gap of ``_TOP_GAP_M`` (a hand hovering above the object is not its top)."""
        if self.depth is None:
            return math.nan
        column = np.array([[footprint[0], footprint[1], footprint[2] + h] for h in (0.0, _TOP_MAX_M)])
        uv = self.project(column)
        if not np.all(np.isfinite(uv)):
            return math.nan
        pad = max(6, round(0.06 * self.width))
        u0, u1 = int(np.floor(uv[:, 0].min())) - pad, int(np.ceil(uv[:, 0].max())) + pad + 1
        v0, v1 = int(np.floor(uv[:, 1].min())) - pad, int(np.ceil(uv[:, 1].max())) + pad + 1
        pts = self._points(u0, u1, v0, v1)
        near = pts[(np.hypot(pts[:, 0] - footprint[0], pts[:, 1] - footprint[1]) <= _TOP_RADIUS_M)
                   & (pts[:, 2] <= footprint[2] + _TOP_MAX_M) & (pts[:, 2] >= footprint[2] - _TOP_GAP_M)]
        if not len(near):
            return math.nan
        zs = np.sort(near[:, 2])
        top = float(zs[0])
        for z in zs:
            if z - top > _TOP_GAP_M:
                break
            top = max(top, float(z))
        return top

    def metres_per_pixel(self, u: float, v: float, z_world: float) -> float:
        """[m] how far one pixel moves the ray's point on the plane ``z_world`` at (u, v) (the larger of
        the two image directions); NaN where the ray misses it."""
        p = self.on_plane(u, v, z_world)
        pu, pv = self.on_plane(u + 1.0, v, z_world), self.on_plane(u, v + 1.0, z_world)
        if p is None or pu is None or pv is None:
            return math.nan
        return float(max(np.linalg.norm(pu - p), np.linalg.norm(pv - p)))


def oracle_pick(spec: Locate, scene: SceneDescription) -> SceneObject | None:
    """The scene object ``spec`` names: of kind ``spec.object`` on the table (held ones excluded), the
    one farthest to ``spec.side`` when given (left: largest world y); None when there is none."""
    found = [o for o in scene.objects if o.kind == spec.object and o.held_by is None
             and all(math.isfinite(v) for v in o.position)]
    if not found:
        return None
    if spec.side:
        return max(found, key=lambda o: o.position[1] if spec.side == "left" else -o.position[1])
    return found[0]


def describe_missing(specs: Sequence[Locate], found: Sequence[ObjectEstimate]) -> str:
    """A reason naming the specs without an estimate ("" when each has one)."""
    have = {e.arm for e in found}
    missing = [f"{'left' if s.arm == 0 else 'right'} arm's {s.words}" for s in specs if s.arm not in have]
    return f"no position for the {', '.join(missing)}" if missing else ""


def from_footprint_pixel(spec: Locate, u: float, v: float, view: CameraView, *, confidence: float, sigma_px: float,
                         method: str, table_z: float | None = None) -> tuple[ObjectEstimate | None, str]:
    """An estimate from the pixel of the object's footprint centre: its ray through the table height.

    Args:
        spec: the object.
        u, v: [px] the pixel (full image, pixel centres at integers).
        view: the frame's camera (its depth gives the table height around the pixel).
        confidence: [0, 1] the backend's.
        sigma_px: [px] the pixel's expected error (1 sigma); the uncertainty is that times the metres a
            pixel spans on the table there.
        method: how the pixel was found.
        table_z: [m] the table height to use where the depth gives none (None: no estimate then).

    Returns:
        ``(estimate, "")`` or ``(None, reason)``.
    """
    name = f"{'left' if spec.arm == 0 else 'right'} arm's {spec.words}"
    if not (math.isfinite(u) and math.isfinite(v)) or not view.in_image(u, v):
        return None, f"the {name} pixel ({u:.1f}, {v:.1f}) is off the image"
    z = view.table_height(u, v)
    if not math.isfinite(z):
        if table_z is None:
            return None, f"no depth around the {name} pixel to find the table height"
        z = float(table_z)
    point = view.on_plane(u, v, z)
    if point is None:
        return None, f"the {name} pixel's ray does not meet the table"
    sigma = float(sigma_px) * view.metres_per_pixel(u, v, z)
    return ObjectEstimate(spec.arm, spec.object, (float(point[0]), float(point[1]), z), (float(u), float(v)),
                          float(confidence), sigma, method, top_height=view.top_height(point)), ""


def from_surface_pixel(spec: Locate, u: float, v: float, view: CameraView, *, sigma_m: float,
                       method: str) -> tuple[ObjectEstimate | None, str]:
    """An estimate from a pixel on the object's visible surface (a pointing answer): the depth's point
    there, its x, y standing in for the centre, on the table height around it.

    Returns:
        ``(estimate, "")`` or ``(None, reason)`` (no depth at the pixel, no table height).
    """
    name = f"{'left' if spec.arm == 0 else 'right'} arm's {spec.words}"
    if not view.in_image(u, v):
        return None, f"the {name} pixel ({u:.1f}, {v:.1f}) is off the image"
    surface = view.surface_point(u, v)
    z = view.table_height(u, v)
    if surface is None or not math.isfinite(z):
        return None, f"no depth at the {name} pixel"
    footprint = np.array([surface[0], surface[1], z])
    return ObjectEstimate(spec.arm, spec.object, (float(footprint[0]), float(footprint[1]), z), (float(u), float(v)),
                          -1.0, float(sigma_m), method, top_height=view.top_height(footprint)), ""
