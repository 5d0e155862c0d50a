"""Image formation: what a run shows the encoder of a mesh, from the scene to the encoder's input.

``ImageFormation`` holds the scenes of one mesh (state: Mitsuba scenes with their positions) and
forms the images of a batch of views, differentiable in the vertices:

- ``background="environment"``: the scene's random environment map is the background, and lights
  the mesh too (``scenes/default.xml``);
- ``background="screen"``: the reference's. The mesh is rendered on black, its coverage M is
  rendered with its own silhouette gradients (``scenes/coverage.xml``), and the view's screen
  background B is composited behind it, I = RGB_on_black + (1 − M)·B: B lights nothing, and each
  edge keeps the background's side of its gradient, which a composite over the alpha channel
  would lose (``direct_projective`` splats its silhouette samples with alpha 1, so d(alpha)/dV = 0).
  Both passes use the view's seed, so they take the same pixel samples.
- ``background="white"``: as "screen", with a white screen behind every view (Geometry in Style's).

``encoder_input`` applies the tone: sRGB, or the linear values as rendered (the reference's).
"""
from __future__ import annotations

import numpy as np
import torch

from .backgrounds import composite
from .colour import linear_to_srgb
from .differentiable import render_views
from .renderer import Renderer
from .scenes import COVERAGE_SCENE

__all__ = ["ImageFormation", "BACKGROUNDS", "TONES"]

BACKGROUNDS = ("environment", "screen", "white")
TONES = ("srgb", "linear")


class ImageFormation:
    """The scenes of one mesh and how its images are formed.

    Parameters
    ----------
    V : (n,3) float array, initial vertex positions; F : (m,3) int array.
    scene, res, spp, sppp, device : as ``Renderer``'s.
    background : "environment", "screen" or "white" (module docstring); tone : "srgb" or "linear".
    """

    def __init__(self, V, F, *, scene=None, res: int = 224, spp: int = 4, sppp: int = 1, device=None,
                 background: str = "environment", tone: str = "srgb"):
        if background not in BACKGROUNDS or tone not in TONES:
            raise ValueError(f"background={background!r}, tone={tone!r}: choose from {BACKGROUNDS} and {TONES}")
        self.background, self.tone = background, tone
        kw = dict(res=res, spp=spp, sppp=sppp, device=device)
        self.renderer = Renderer(V, F, scene=scene, environment=background == "environment", **kw)
        self.coverage = Renderer(V, F, scene=COVERAGE_SCENE, **kw) if background != "environment" else None

    def set_positions(self, V) -> None:
        """Put V (n,3) into every scene (once: unless they hold it already)."""
        for r in self.renderers:
            r.set_positions(V)

    @property
    def renderers(self) -> tuple[Renderer, ...]:
        return (self.renderer,) if self.coverage is None else (self.renderer, self.coverage)

    @property
    def uploads(self) -> int:
        """How many times vertex positions went into the scenes (benchmarks, tests)."""
        return sum(r.uploads for r in self.renderers)

    def images(self, V: torch.Tensor, cameras, backgrounds, seeds, times: dict | None = None,
               silhouette_weights=None) -> torch.Tensor:
        """The views' images, (b,res,res,3) float32 linear, differentiable in V (n,3).

        backgrounds : one per view: lat-long (h,w,3) images for the environment, or (res,res,3)
        screen images. times, silhouette_weights : as ``render_views``'.
        """
        if self.coverage is None:
            return render_views(self.renderer, V, cameras, backgrounds, seeds, times, silhouette_weights)
        none = [None] * len(cameras)
        rgb = render_views(self.renderer, V, cameras, none, seeds, times, silhouette_weights)
        mask = render_views(self.coverage, V, cameras, none, seeds, times, silhouette_weights)
        B = torch.from_numpy(np.stack([np.asarray(b, dtype=np.float32) for b in backgrounds]))
        return composite(rgb, mask, B)

    def encoder_input(self, images: torch.Tensor) -> torch.Tensor:
        """(b,H,W,3) linear images -> (b,3,H,W) as the encoder is shown them (the tone)."""
        x = images.permute(0, 3, 1, 2)
        return linear_to_srgb(x) if self.tone == "srgb" else x
