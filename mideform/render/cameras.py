"""Cameras and lights: random views as in the TextDeformer reference, and fixed preview views.

Convention: y is up; a camera at elevation ``el`` and azimuth ``az`` (degrees) sits at
``dist · (cos el · sin az, sin el, cos el · cos az)`` and looks at the origin. Azimuth 0 is
the front (+z), 90 the right side (+x).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

__all__ = ["Camera", "sample_cameras", "fixed_cameras", "FIXED_VIEWS", "look_at", "framing_distance", "scaled", "with_key_light",
           "FRAMED_MARGIN", "REFERENCE_ELEV_BETA", "close_view_pairs", "reference_fov", "framed"]


@dataclass(frozen=True)
class Camera:
    """A pinhole camera looking at ``target``, with the light that goes with it.

    elevation, azimuth, fov in degrees; distance in scene units; ``light_dir`` (3,) is the
    unit direction light travels in (from the light towards the scene). ``upside_down``: the image's
    up is −y, so that a view from below shows the underside the way a view from above shows a top.
    """

    elevation: float
    azimuth: float
    distance: float
    fov: float
    light_dir: tuple = (0.0, 0.0, -1.0)
    target: tuple = (0.0, 0.0, 0.0)
    upside_down: bool = False

    @property
    def origin(self) -> np.ndarray:
        """Camera position (3,)."""
        el, az = np.radians(self.elevation), np.radians(self.azimuth)
        d = np.array([np.cos(el) * np.sin(az), np.sin(el), np.cos(el) * np.cos(az)])
        return np.asarray(self.target) + self.distance * d

    @property
    def up(self) -> np.ndarray:
        # straight above or below: the usual y-up is parallel to the view direction
        up = np.array([0.0, 0.0, -1.0]) if abs(self.elevation) > 89.9 else np.array([0.0, 1.0, 0.0])
        return -up if self.upside_down else up

    def to_world(self) -> np.ndarray:
        """Camera-to-world (4,4), Mitsuba's convention (camera looks along its +z)."""
        return look_at(self.origin, np.asarray(self.target, dtype=np.float64), self.up)

    def project(self, V, res: int):
        """Pixel coordinates and depth of points.

        V : (n,3) array or torch tensor -> (uv (n,2) float, x right / y down in pixels of a
        res×res image; depth (n,)), of V's kind (a tensor stays on its device).
        """
        import torch  # here, not at the top: the config (and so ``mideform --help``) imports this module

        M = np.linalg.inv(self.to_world())
        tensor = isinstance(V, torch.Tensor)
        Vt = V if tensor else torch.as_tensor(np.asarray(V, dtype=np.float64))
        R, t = (torch.as_tensor(a, dtype=Vt.dtype, device=Vt.device) for a in (M[:3, :3], M[:3, 3]))
        P = Vt @ R.T + t
        depth = P[:, 2]
        f = 0.5 * res / np.tan(0.5 * np.radians(self.fov))
        # Mitsuba's camera: +x of camera space maps to the left of the image (depth 0: inf, no warning)
        uv = torch.stack([0.5 * res - f * P[:, 0] / depth, 0.5 * res - f * P[:, 1] / depth], dim=1)
        return (uv, depth) if tensor else (uv.numpy(), depth.numpy())


def look_at(origin: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(4,4) camera-to-world matrix as Mitsuba's ``Transform4f.look_at`` builds it."""
    d = target - origin
    d = d / np.linalg.norm(d)
    left = np.cross(up, d)
    left = left / np.linalg.norm(left)
    new_up = np.cross(d, left)
    M = np.eye(4)
    M[:3, 0], M[:3, 1], M[:3, 2], M[:3, 3] = left, new_up, d, origin
    return M


def _light_near(camera_dir: np.ndarray, rng: np.random.Generator, spread_deg: float) -> np.ndarray:
    """A light direction at most ``spread_deg`` from the camera's view direction (from behind it).

    Uniform over the spherical cap around ``camera_dir``.
    """
    axis = np.cross(camera_dir, rng.normal(size=3))
    axis /= np.linalg.norm(axis)
    cos_t = rng.uniform(np.cos(np.radians(spread_deg)), 1.0)
    sin_t = np.sqrt(1.0 - cos_t**2)
    other = np.cross(axis, camera_dir)  # perpendicular to camera_dir, unit
    return cos_t * camera_dir + sin_t * other


def _light_cosine(camera_dir: np.ndarray, u: tuple[float, float]) -> np.ndarray:
    """A light direction cosine-weighted over the hemisphere around ``camera_dir``, from two
    uniform numbers u, as the reference's ``cosine_sample`` around the camera position (its light
    has no falloff)."""
    helper = np.array([0.0, 1.0, 0.0]) if abs(camera_dir[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    dx = np.cross(camera_dir, helper)
    dx /= np.linalg.norm(dx)
    dy = np.cross(camera_dir, dx)
    phi, s = 2.0 * np.pi * u[0], u[1]
    return np.cos(phi) * np.sqrt(1 - s) * dx + np.sin(phi) * np.sqrt(1 - s) * dy + np.sqrt(s) * camera_dir


def reference_fov(fov: float) -> float:
    """The field of view the reference renders with when it draws ``fov`` degrees: its projection
    matrix is an integer array, so 1/tan(fov/2) is truncated to 1, 2 or 3 (``utilities/camera.py``)
    and U(30°, 90°) becomes 90° (p ≈ 0.61), 53.1° (0.27) or 36.9° (0.11)."""
    return float(np.degrees(2.0 * np.arctan(1.0 / int(1.0 / np.tan(np.radians(fov) / 2.0)))))


REFERENCE_ELEV_BETA = 5.0  # the reference's view elevations, Beta(1, 5)·60°: 10° on average
FRAMED_MARGIN = (0.85, 1.35)  # framed cameras: the shape's half size over the view's half width, about


def sample_cameras(
    rng: np.random.Generator,
    n_views: int,
    extent: float = 1.0,
    elev_max: float = 60.0,
    dist_range=(2.5, 3.5),
    fov_range=(30.0, 90.0),
    light_spread: float = 30.0,
    framed: bool = False,
    elev_beta: float = REFERENCE_ELEV_BETA,
    flip: float = 0.0,
    location_limit: float = 0.0,
    light: str = "cap",
    fov_rounding: bool = False,
) -> list[Camera]:
    """Random views as in the TextDeformer reference.

    Elevation Beta(1,elev_beta)·elev_max (the reference's 5: mostly from the side, 10° on average;
    2: 20° on average, the tops are seen more), azimuth U(0,360), distance U(dist_range)·extent (extent = the
    current mesh's half longest side; 1 for a normalised mesh), fov U(fov_range), look-at the
    origin, light direction sampled around the camera. Deterministic for a given ``rng`` state.

    framed : instead of ``dist_range``, put each camera at ``framing_distance`` for its fov, with a
    margin U(FRAMED_MARGIN): the reference distances with a wide fov leave the shape a few pixels
    across and with a narrow one crop it (the bundled encoder is trained on framed views).
    flip : share of views taken from below instead (elevation negated) and upside down
    (``Camera.upside_down``): the encoder sees the underside as it sees a top. Views from above
    see a shape's bottom edge-on at best, so it gets little gradient and stays as it was (a sphere
    pulled towards "a cube" keeps a round bottom); encoders know objects the right way up, so the
    view is turned rather than shown from below. 0 (the reference) draws nothing extra from ``rng``.
    location_limit : the reference's location augmentation: the model moves by a random world-space
    offset (x, y, 0), each coordinate U(−limit, limit), which here moves camera and target by the
    opposite offset (the view direction and the light stay). 0 (off) draws nothing from ``rng``.
    light : "cap", uniform within ``light_spread`` of the view direction, or "cosine", the
    reference's cosine-weighted hemisphere around it; with the location offset, around the moved
    camera's position, as there (the light follows the offset).
    fov_rounding : each drawn fov rounded as the reference's integer projection matrix rounds it
    (``reference_fov``).
    """
    cams, cosine_draws = [], []
    for _ in range(n_views):
        el = float(rng.beta(1.0, elev_beta) * elev_max)
        az = float(rng.uniform(0.0, 360.0))
        dist = float(rng.uniform(*dist_range) * extent)
        fov = float(rng.uniform(*fov_range))
        if fov_rounding:
            fov = reference_fov(fov)
        if framed:
            dist = framing_distance(extent, fov, margin=float(rng.uniform(*FRAMED_MARGIN)))
        flipped = flip > 0 and bool(rng.random() < flip)
        el = -el if flipped else el
        c = Camera(el, az, dist, fov, upside_down=flipped)
        if light == "cosine":  # the direction is made once the camera has its offset (below)
            cosine_draws.append((float(rng.uniform()), float(rng.uniform())))
        else:
            c = replace(c, light_dir=tuple(_light_near(-c.origin / np.linalg.norm(c.origin), rng, light_spread)))
        cams.append(c)
    if location_limit > 0:  # drawn after the views, so that they are the same views, moved
        offsets = rng.uniform(-location_limit, location_limit, size=(len(cams), 2))
        cams = [replace(c, target=(-float(dx), -float(dy), 0.0)) for c, (dx, dy) in zip(cams, offsets)]
    if light == "cosine":  # around the camera's position in the mesh's frame, offset and all
        cams = [replace(c, light_dir=tuple(_light_cosine(-c.origin / np.linalg.norm(c.origin), u)))
                for c, u in zip(cams, cosine_draws)]
    return cams


def scaled(camera: Camera, factor: float) -> Camera:
    """``camera`` with its position and target scaled about the origin by ``factor``: a mesh V (n,3)
    seen through it renders as V / factor does through ``camera`` (the light and the background
    are at infinity). Framed cameras frame a shape of half size e·factor as ``camera`` frames e."""
    return replace(camera, distance=camera.distance * factor, target=tuple(float(factor * x) for x in camera.target))


FIXED_VIEWS = {"front": (0.0, 0.0), "side": (0.0, 90.0), "back": (0.0, 180.0), "top": (90.0, 0.0),
               "three_quarter": (20.0, 45.0)}


def fixed_cameras(names=("front", "side", "back", "top"), extent: float = 1.0, fov: float = 45.0) -> list[Camera]:
    """Preview cameras by name (see ``FIXED_VIEWS``), framing a mesh of the given extent."""
    unknown = [n for n in names if n not in FIXED_VIEWS]
    if unknown:
        raise ValueError(f"unknown view(s) {unknown}; choose from {', '.join(FIXED_VIEWS)}")
    dist = framing_distance(extent, fov)
    return [with_key_light(Camera(*FIXED_VIEWS[n], dist, fov)) for n in names]


def framing_distance(extent: float, fov: float, margin: float = 1.15) -> float:
    """Distance at which a shape of half-size ``extent`` fills a view of ``fov`` degrees (with a margin)."""
    return margin * extent / np.tan(0.5 * np.radians(fov)) + extent


def with_key_light(c: Camera) -> Camera:
    """The camera with a key light from above-left of it, so that previews and figures show shape."""
    view_dir = -c.origin / np.linalg.norm(c.origin)
    light = view_dir + 0.4 * np.cross(view_dir, c.up) - 0.4 * c.up
    return replace(c, light_dir=tuple(light / np.linalg.norm(light)))


def close_view_pairs(elevations, azimuths, max_elev: float = 30.0, max_azim: float = 20.0) -> list[tuple[int, int]]:
    """Pairs (i<j) of views with |Δelevation| < max_elev and |Δazimuth| < max_azim, in degrees.

    The reference's thresholds (30°, 20°). The azimuth difference wraps at 360° (350° and 5° are
    15° apart); the reference compares raw azimuths, which misses such pairs.
    elevations, azimuths : (k,) degrees. Returns a list of index pairs.
    """
    el = np.asarray(elevations, dtype=np.float64)
    az = np.asarray(azimuths, dtype=np.float64)
    d_az = np.abs((az[:, None] - az[None, :] + 180.0) % 360.0 - 180.0)
    d_el = np.abs(el[:, None] - el[None, :])
    i, j = np.nonzero(np.triu((d_az < max_azim) & (d_el < max_elev), k=1))
    return list(zip(i.tolist(), j.tolist()))


def framed(V, recentre: bool):
    """V (n,3) as the cameras see it: re-centred on its vertex mean with ``recentre`` (the
    reference's, whose Poisson solve re-centres; differentiable in a torch V), else V itself."""
    return V - V.mean(0) if recentre else V
