"""The guidance interface: what turns the rendered views of the deformed mesh into loss terms, and
the registry of the guidances a run can name (``--guidance``).

A run's ``Deformation`` renders the views of an iteration and hands them to its guidance as
``RenderedViews``; the guidance returns its loss terms by name. The identity regulariser belongs
to the parameterisation and is added by the deformation, not here.

Each guidance is a ``GuidanceKind`` in ``GUIDANCES``: its settings and their checks, its loss
terms, its error types, how it loads what it needs (before a run writes anything) and how it
builds the ``Guidance`` a run steps with. The two shipped are in their own folders,
``guidance/clip/`` (TextDeformer's CLIP terms) and ``guidance/diffusion/`` (score distillation);
``docs/extending.md`` says how to add a third.
"""
from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Protocol

from ..options import LossTerm, Registry  # noqa: F401  (LossTerm: a guidance declares its terms with it)

if TYPE_CHECKING:
    import torch

__all__ = ["Guidance", "RenderedViews", "Clock", "Combined", "LossTerm", "GuidanceKind", "GUIDANCES",
           "register_guidance", "guidance_parts"]


@dataclass
class RenderedViews:
    """One iteration's views of the deformed mesh, as a guidance is given them.

    renders : (b,3,H,W) the views, tone-mapped as an encoder is shown them, differentiable in the vertices
    views : the iteration's ``optimize.views.Views`` (cameras, iteration, view-consistency pairs)
    source_renders : (b,3,H,W) the source seen from the views' source cameras (no gradient), for a
        guidance whose ``uses_source`` is true; else None
    visibility : per view of ``views.vc_views``, (visible (n,) bool, uv (n,2) pixel coordinates)
        of every vertex (``Renderer.visibility``), for a guidance whose ``uses_visibility`` is
        true; else ()
    pass_index : which of the iteration's passes (``Guidance.passes``) these views are for, from 0
    """

    renders: torch.Tensor
    views: object
    source_renders: torch.Tensor | None = None
    visibility: tuple = ()
    pass_index: int = 0


class Clock:
    """Seconds per stage, charged by wrapping the work: ``with clock("render_fwd"): …``."""

    def __init__(self):
        self.times: dict[str, float] = {}

    @contextlib.contextmanager
    def __call__(self, stage: str):
        start = time.perf_counter()
        try:
            yield
        finally:
            self.charge(stage, time.perf_counter() - start)

    def charge(self, stage: str, seconds: float) -> None:
        """Add ``seconds`` measured elsewhere (a backward pass's split) to ``stage``."""
        self.times[stage] = self.times.get(stage, 0.0) + seconds


class Guidance(Protocol):
    """Turns the views of the deformed mesh into loss terms.

    terms(rendered, clock) -> {name: scalar tensor}, differentiable in ``rendered.renders``; it
    charges its forward time to ``clock``'s "guidance_fwd" (``optimize.deformation.STAGES``).
    passes : how many loss, backward and Adam passes an iteration takes (1 for CLIP; Geometry in
    Style's score distillation takes 2). describe() : a JSON-ready dict for ``summary.json``.

    Optional, read with their defaults where absent: uses_source (False) and uses_visibility
    (False), whether the deformation should render the source from the same views and find which
    vertices the view-consistency views see; similarities ((k,) per target, the last call's mean
    similarity of the views to it, logged; none by default); encoder (the loaded encoder, whose
    ``describe()`` is the summary's "encoder").
    """

    passes: int

    def terms(self, rendered: RenderedViews, clock: Clock) -> dict[str, torch.Tensor]: ...

    def describe(self) -> dict: ...


class Combined:
    """Several guidances' terms together (score distillation with CLIP's terms weighted too).

    passes are the most any part takes; a part that takes fewer gives the same terms again on the
    later passes. similarities are the first part's that has any."""

    def __init__(self, *parts):
        self.parts = parts
        self.uses_source = any(getattr(p, "uses_source", False) for p in parts)
        self.uses_visibility = any(getattr(p, "uses_visibility", False) for p in parts)
        self.passes = max(p.passes for p in parts)
        self.encoder = next((p.encoder for p in parts if getattr(p, "encoder", None) is not None), None)

    @property
    def similarities(self):
        found = [s for s in (getattr(p, "similarities", None) for p in self.parts) if s is not None]
        return next((s for s in found if s.numel()), found[0] if found else None)

    def terms(self, rendered: RenderedViews, clock: Clock) -> dict[str, torch.Tensor]:
        out = {}
        for p in self.parts:
            out.update(p.terms(rendered, clock))
        return out

    def describe(self) -> dict:
        return {"kind": "combined", "parts": [p.describe() for p in self.parts]}


@dataclass(frozen=True)
class GuidanceKind:
    """A guidance a run can name with ``--guidance``.

    name : the name; help : one line for the docs.
    terms : its ``LossTerm``s, in the order they are logged.
    settings : a frozen dataclass of the settings it adds to ``DeformConfig``, each declared with
        ``options.option(...)`` (None: none).
    check : cfg -> None, raising ``ConfigError`` (one line) for its settings that do not go
        together; run by ``DeformConfig.validate`` when it is the run's guidance.
    prepare : (cfg, device, given) -> what ``build`` needs, loaded and checked before the run
        writes anything (a missing model: one line); given : {name: object} the caller passed in
        (``deform(encoder=…)``).
    build : (prepared, cfg, n_verts, device, precision) -> a ``Guidance``.
    errors : () -> its exception types whose message is meant for the user (the command line prints
        them in one line); a function, so that they are imported only when asked for.
    keep_best : the terms whose lowest value's mesh the run writes as ``best_<term>.obj`` (besides the total).
    joins : its terms can be weighted into a run of another guidance (CLIP's, beside score
        distillation): there its weights are 0 unless the user gives them, and it joins when one
        of them is non-zero.
    """

    name: str
    help: str
    terms: tuple[LossTerm, ...]
    prepare: Callable[..., Any]
    build: Callable[..., Guidance]
    settings: type | None = None
    check: Callable[[Any], None] | None = None
    errors: Callable[[], tuple] | None = None
    keep_best: tuple = ()
    joins: bool = False

    def weighted(self, cfg) -> bool:
        """Whether any of its terms has a non-zero weight in ``cfg``."""
        return any(t.weight_in(cfg) for t in self.terms)


GUIDANCES = Registry("guidance")


def register_guidance(kind: GuidanceKind) -> GuidanceKind:
    """Enter a guidance in ``GUIDANCES`` (``--guidance NAME`` and ``guidance=NAME`` then choose it)."""
    return GUIDANCES.register(kind)


def guidance_parts(cfg) -> list[GuidanceKind]:
    """The guidances a run of ``cfg`` combines: its own (``cfg.guidance``), then every other that
    ``joins`` and is weighted."""
    own = GUIDANCES[cfg.guidance]
    return [own] + [k for k in GUIDANCES.entries() if k is not own and k.joins and k.weighted(cfg)]
