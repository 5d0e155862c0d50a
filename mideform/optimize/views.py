"""The random views of one iteration, as a pure function of (config, iteration, extent, source extent).

Every iteration draws its cameras, backgrounds, Mitsuba seeds and view-consistency selection
from ``default_rng([seed, t])`` in that order, so a run is reproducible and a resumed run sees
exactly the views an uninterrupted one would.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import DeformConfig
from ..render.backgrounds import random_background, screen_background
from ..render.cameras import Camera, close_view_pairs, sample_cameras, scaled
from ..render.renderer import BACKGROUND_SIZE

__all__ = ["Views", "iteration_views", "vc_active", "location_limit"]


@dataclass(frozen=True)
class Views:
    """The views of one iteration.

    cameras, backgrounds, seeds : one per view; a background is an (h,w,3) float lat-long image
    for the scene's environment, or with ``--background screen`` a (res,res,3) screen image. vc_views : the
    indices of the views that get patch tokens for view consistency (empty when it is off this
    iteration); vc_pairs : pairs (i, j) of positions in ``vc_views`` to compare.
    silhouette_weights : None (every view gets its silhouette derivative), or per view the weight
    of its silhouette derivative: views/chosen on the chosen ones, 0 on the rest.
    source_cameras : the cameras the source is seen through for the directional loss (None: ``cameras``).
    iteration : the iteration these views are of (score distillation seeds its noise with it).
    """

    cameras: tuple[Camera, ...]
    backgrounds: tuple[np.ndarray, ...]
    seeds: tuple[int, ...]
    vc_views: tuple[int, ...] = ()
    vc_pairs: tuple[tuple[int, int], ...] = ()
    silhouette_weights: tuple[float, ...] | None = None
    source_cameras: tuple[Camera, ...] | None = None
    iteration: int = 0

    def __len__(self) -> int:
        return len(self.cameras)


def location_limit(extent: float) -> float:
    """The reference's location augmentation limit: ``dist_min // 2`` with its dist_min 2.5 scaled by
    the adaptive distance multiplier (here the mesh's half size): 0, 1 or 2 units for most meshes."""
    return float((2.5 * extent) // 2)


def vc_active(cfg: DeformConfig, t: int) -> bool:
    """Whether iteration t has the view-consistency term."""
    return cfg.vc and cfg.beta > 0 and cfg.views >= 2 and t % cfg.vc_every == 0


def iteration_views(cfg: DeformConfig, t: int, extent: float, source_extent: float | None = None) -> Views:
    """The views of iteration t of a run with settings ``cfg``; extent : the mesh's half size now;
    source_extent : the source's (None: the same).

    Framed cameras frame the mesh as it is now; the source, which the directional loss compares it
    with, is framed to its own size (``source_cameras``: the same views scaled by source_extent /
    extent), as the bundled encoder's training pairs are, each shape normalised: through the current
    mesh's cameras, a grown mesh's source would look smaller, an image change no training pair has.
    The reference's cameras stay shared, as there."""
    rng = np.random.default_rng([cfg.seed, t])
    cams = sample_cameras(rng, cfg.views, extent=extent, framed=cfg.cameras == "framed",
                          dist_range=(2.5, cfg.dist_max), fov_range=(cfg.fov_min, cfg.fov_max),
                          elev_beta=cfg.elev_beta, flip=cfg.flip_views, light_spread=cfg.light_spread,
                          location_limit=location_limit(extent) if cfg.aug_loc else 0.0, light=cfg.light,
                          fov_rounding=cfg.fov == "reference")
    if cfg.background == "screen":
        bgs = tuple(screen_background(rng, cfg.res) for _ in cams)
    elif cfg.background == "white":  # draws nothing: the other draws stay as they were
        bgs = tuple(np.ones((cfg.res, cfg.res, 3), np.float32) for _ in cams)
    else:
        bgs = tuple(random_background(rng, None, BACKGROUND_SIZE) for _ in cams)
    seeds = tuple(int(x) for x in rng.integers(0, 2**31 - 2, size=len(cams)))
    sel, pairs = _vc_selection(cams, cfg.vc_views, rng) if vc_active(cfg, t) else ((), ())
    own = cfg.cameras == "framed" and source_extent is not None and source_extent != extent
    src = tuple(scaled(c, source_extent / extent) for c in cams) if own else None
    return Views(tuple(cams), bgs, seeds, tuple(sel), tuple(pairs), _silhouette_weights(len(cams), cfg.silhouette_views, rng),
                 src, t)


def _silhouette_weights(k: int, share: float, rng: np.random.Generator):
    """None for share 1; else ceil(share·k) of the k views drawn at random (drawn last, so the other
    draws stay those of share 1), weighted k/chosen, the others 0."""
    if share >= 1.0:
        return None
    j = max(1, int(np.ceil(share * k - 1e-9)))
    w = np.zeros(k)
    w[rng.choice(k, j, replace=False)] = k / j
    return tuple(float(x) for x in w)


def _vc_selection(cams, vc_views: int, rng: np.random.Generator):
    """Which views get patch tokens, and which pairs of them to compare. Views the right way up are
    not paired with upside-down ones: their patch tokens differ by the turn.

    vc_views : 0 (or ≥ the number of views) for all views, paired by ``close_view_pairs``; else
    a random anchor and its nearest views, until vc_views are chosen (one draw from ``rng``).
    """
    k = len(cams)
    el = [c.elevation for c in cams]
    az = [c.azimuth for c in cams]
    flip = np.array([c.upside_down for c in cams])

    def same_way_up(pairs, views):
        """The pairs (indices into ``views``) whose two views are turned the same way."""
        return [(i, j) for i, j in pairs if flip[views[i]] == flip[views[j]]]

    if vc_views == 0 or vc_views >= k:
        return list(range(k)), same_way_up(close_view_pairs(el, az), range(k))
    d_az = np.abs((np.subtract.outer(az, az) + 180.0) % 360.0 - 180.0)
    dist = d_az + np.abs(np.subtract.outer(el, el)) + 1e3 * (flip[:, None] != flip[None, :])
    chosen = [int(rng.integers(k))]
    while len(chosen) < vc_views:
        rest = [i for i in range(k) if i not in chosen]
        chosen.append(min(rest, key=lambda i: dist[i, chosen].min()))
    chosen.sort()
    sel_el, sel_az = [el[i] for i in chosen], [az[i] for i in chosen]
    return chosen, same_way_up(close_view_pairs(sel_el, sel_az, max_elev=90.0, max_azim=90.0), chosen)
