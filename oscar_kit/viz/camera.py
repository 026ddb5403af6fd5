"""The viewer's camera: a fixed perspective :class:`Camera`, its projection and its placement.

:func:`auto_camera` picks a camera that frames the arm, the obstacles and given points with the
fewest of them hidden behind obstacles; :func:`fixed_camera` checks a camera given by position
and target; :func:`aim_camera` puts a meshcat page's camera there. Positions are in the world
frame [m] with z up; fields of view are vertical [deg].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from oscar_kit.errors import InvalidArgument
from oscar_kit.scene import Scene
from oscar_kit.viz.drawing import FloatArray, translation

#: Default vertical field of view of the camera [deg].
DEFAULT_FOV_DEG = 45.0

#: Camera headings tried by :func:`auto_camera`, relative to the obstacles' azimuth [deg], and
#: elevations [deg], in order of preference.
_VIEW_OFFSETS_DEG = (-65.0, 65.0, -40.0, 40.0, -90.0, 90.0, -120.0, 120.0)
_VIEW_ELEVATIONS_DEG = (35.0, 50.0, 65.0)


@dataclass(frozen=True)
class Camera:
    """A fixed perspective camera.

    Attributes:
        position: Camera position in the world frame [m].
        target: The point it looks at [m]; world z is up in the image.
        fov_deg: Vertical field of view [deg].
    """

    position: tuple[float, float, float]
    target: tuple[float, float, float]
    fov_deg: float = DEFAULT_FOV_DEG

    def project(self, points: npt.ArrayLike, width: int, height: int) -> FloatArray:
        """Pixel coordinates (column, row) of world points [m] in a ``width`` x ``height`` image.

        The pinhole model of three.js's ``PerspectiveCamera`` looking at ``target`` with world
        z up; points behind the camera come out as NaN.
        """
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        eye, at = np.array(self.position), np.array(self.target)
        forward = (at - eye) / np.linalg.norm(at - eye)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        rel = p - eye
        depth = rel @ forward
        focal = 0.5 * height / math.tan(math.radians(self.fov_deg) / 2.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            col = 0.5 * width + focal * (rel @ right) / depth
            row = 0.5 * height - focal * (rel @ up) / depth
        out = np.stack([col, row], axis=1)
        out[depth <= 0] = np.nan
        return out


def _camera(eye: FloatArray, at: FloatArray, fov_deg: float) -> Camera:
    return Camera(
        (float(eye[0]), float(eye[1]), float(eye[2])),
        (float(at[0]), float(at[1]), float(at[2])),
        float(fov_deg),
    )


def fixed_camera(
    position: npt.ArrayLike, target: npt.ArrayLike, fov_deg: float = DEFAULT_FOV_DEG
) -> Camera:
    """The camera at ``position`` [m] looking at ``target`` [m] (world z up).

    Raises:
        InvalidArgument: Non-finite points, coincident points, or a field of view outside
            (0°, 180°).
    """
    eye = np.asarray(position, dtype=np.float64)
    at = np.asarray(target, dtype=np.float64)
    if eye.shape != (3,) or at.shape != (3,) or not np.all(np.isfinite([*eye, *at])):
        raise InvalidArgument("camera position and target must be 3 finite numbers [m] each")
    offset = eye - at
    if np.linalg.norm(offset) < 1e-6:
        raise InvalidArgument("camera position and target must differ")
    if np.linalg.norm(offset[:2]) < 1e-6:
        raise InvalidArgument("the camera must not look straight up or down (z is up)")
    if not 0.0 < fov_deg < 180.0:
        raise InvalidArgument(f"fov_deg must be in (0, 180) [deg], got {fov_deg!r}")
    return _camera(eye, at, fov_deg)


def aim_camera(vis: Any, prefix: str, camera: Camera) -> None:
    """Put the camera of the meshcat page ``vis`` at ``camera``; the drawing is at ``prefix``."""
    eye, at = np.array(camera.position), np.array(camera.target)
    dx, dy, dz = eye - at
    # meshcat's orbit controls always look at the three.js origin and cannot be re-aimed
    # by a command, so the drawing is shifted to put the camera's target there.
    vis[prefix].set_transform(translation(-at))
    vis["/Cameras/default"].set_transform(np.eye(4))
    # The camera node lives in meshcat's y-up frame: world (x, y, z) is (x, z, -y) there.
    cam = vis["/Cameras/default/rotated/<object>"]
    cam.set_property("position", [float(dx), float(dz), float(-dy)])
    cam.set_property("fov", float(camera.fov_deg))


def auto_camera(
    scene: Scene | None,
    points_of_interest: Sequence[npt.ArrayLike] = (),
    fov_deg: float = DEFAULT_FOV_DEG,
    *,
    also_in_view: Sequence[npt.ArrayLike] = (),
) -> Camera:
    """A camera that frames the arm, the obstacles and the points, hiding few points.

    The camera looks at the middle of the arm's base, the obstacles and the points from the
    side of the obstacles; of a few headings and elevations it takes the first (in order of
    preference) whose lines of sight to the points cross the fewest obstacles (the first point,
    usually the target, counts five times). The distance fits them all in the field of view.

    Args:
        scene: The obstacles (may be ``None``).
        points_of_interest: World points [m] to keep in view and unoccluded, e.g. the target
            and the hand path.
        fov_deg: Vertical field of view [deg].
        also_in_view: More world points [m] to keep in view (e.g. the arm's joints).
    """
    obstacles = () if scene is None else scene.obstacles
    pois = [np.asarray(p, dtype=np.float64).reshape(3) for p in points_of_interest]
    corners = [np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.6])]
    for o in obstacles:
        corners += list(np.asarray(o.mesh.bounds, dtype=np.float64))
    corners += [np.asarray(p, dtype=np.float64).reshape(3) for p in also_in_view]
    cloud = np.array(corners + pois)
    centre = 0.5 * (cloud.min(axis=0) + cloud.max(axis=0))
    radius = float(np.max(np.linalg.norm(cloud - centre, axis=1)))
    distance = min(max(1.15 * radius / math.sin(math.radians(fov_deg) / 2.0), 1.8), 4.5)
    if obstacles:
        mid = np.mean([np.asarray(o.mesh.bounds).mean(axis=0) for o in obstacles], axis=0)
        azimuth = math.atan2(mid[1], mid[0]) if np.linalg.norm(mid[:2]) > 0.05 else 0.0
    else:
        azimuth = 0.0
    weights = np.ones(len(pois))
    if len(pois):
        weights[0] = 5.0
    samples = np.linspace(0.02, 0.98, 40)
    best: tuple[float, Camera] | None = None
    for elevation_deg in _VIEW_ELEVATIONS_DEG:
        for offset_deg in _VIEW_OFFSETS_DEG:
            view, elevation = azimuth + math.radians(offset_deg), math.radians(elevation_deg)
            direction = np.array(
                [
                    math.cos(elevation) * math.cos(view),
                    math.cos(elevation) * math.sin(view),
                    math.sin(elevation),
                ]
            )
            eye = centre + distance * direction
            score = 0.0
            if pois and obstacles:
                # Points along every line of sight, (n_points * n_samples, 3).
                lines = eye + samples[None, :, None] * (np.array(pois)[:, None, :] - eye)
                flat = lines.reshape(-1, 3)
                hidden = np.zeros(len(pois), dtype=bool)
                for o in obstacles:
                    hidden |= (o.distance(flat) <= 0.0).reshape(len(pois), -1).any(axis=1)
                score = float(weights[hidden].sum())
            camera = _camera(eye, centre, fov_deg)
            if best is None or score < best[0]:
                best = (score, camera)
            if score == 0.0:
                return camera
    if best is None:  # pragma: no cover  (the candidate lists are not empty)
        raise InvalidArgument("no camera candidates")
    return best[1]


__all__ = ["DEFAULT_FOV_DEG", "Camera", "aim_camera", "auto_camera", "fixed_camera"]
