"""The optimisation: parameterisation → solve → render → guidance → losses → Adam.

``Deformation`` holds what a run keeps between iterations and is given its parts, built by the
run (``mideform.run.assemble``): the parameterisation (a prefactored solve and the parameter
Adam moves), the image formation of the deformed mesh and that of the source (Mitsuba scenes),
and the guidance (``guidance.Guidance``: CLIP's terms, or score distillation's, which may take
several passes per iteration, ``passes``: each its own render of the same views from the same
parameters, then a backward pass and an Adam step each, the gradients adding up as Geometry in
Style's loop adds them). ``Deformation.step(t)`` does one
iteration with the views ``iteration_views(config, t, extent, source_extent)``: the guidance's
terms and the parameterisation's identity regulariser, weighted and summed; the chain rule from the loss to the parameter is one ``loss.backward()``, through
``render_views``' Mitsuba adjoint and the solve's prefactored backward.
"""
from __future__ import annotations

import copy
import time
from dataclasses import dataclass

import numpy as np
import torch

from ..config import DeformConfig
from ..guidance.guidance import Clock, RenderedViews
from ..render.cameras import framed
from .losses import identity_loss, loss_weights
from .schedule import step_size
from .views import Views, iteration_views

__all__ = ["Deformation", "StepResult", "STAGES"]


def _half_size(V: torch.Tensor) -> float:
    """Half the longest side of the bounding box of V (n,3): the extent that frames the views."""
    return float((V.max(0).values - V.min(0).values).max()) / 2.0


# the stages a step's seconds are charged to: the solve (the parameterisation's vertices, forward and
# backward), Mitsuba's render and its adjoint, the guidance's forward and backward, Adam, the rest
STAGES = ("solve", "render_fwd", "render_bwd", "guidance_fwd", "guidance_bwd", "optimizer", "other")


@dataclass
class StepResult:
    """One iteration: losses (floats), seconds per stage, whether the step was rolled back, and
    the vertices (n,3) the losses were computed on, with the parameter they were solved from
    (before this iteration's update)."""

    iteration: int
    losses: dict
    times: dict
    rolled_back: bool = False
    lr: float = 0.0
    vertices: torch.Tensor | None = None
    similarities: list | None = None  # per target: mean cosine of the views to it
    parameter: torch.Tensor | None = None  # the parameter ``vertices`` was solved from (before the update)


class Deformation:
    """State of one deformation run, given its parts.

    Parameters
    ----------
    parameterization : the parameterisation (``parameterization.parameterization``): ``parameter``, ``vertices()``,
        ``jacobians(V)``, ``V0``, ``constraints``.
    imaging : ``render.formation.ImageFormation`` of the deformed mesh (its positions change).
    source_imaging : ``ImageFormation`` holding the source as the cameras see it (``framed``),
        put in once by the run.
    guidance : a ``guidance.Guidance``, on the same device.
    config : DeformConfig (lr, lr_decay, iters, recentre, the loss weights, the views' settings).
    device : "cpu" or "cuda", where every tensor of a step lives and Mitsuba renders.
    precision : the encoder's arithmetic, as recorded in summary.json.
    """

    def __init__(self, parameterization, imaging, source_imaging, guidance, config: DeformConfig, device: str = "cpu",
                 precision: str = "fp32"):
        self.cfg = config
        self.device_name, self.device, self.precision = device, torch.device(device), precision
        self.parameterization, self.imaging, self.source_imaging, self.guidance = parameterization, imaging, source_imaging, guidance
        self.V0 = parameterization.V0  # the rest shape (the source, until a remesh rebases the run)
        self.source = parameterization.V0  # the source, always
        self.source_extent = _half_size(self.V0)
        self.renderer = imaging.renderer  # the deformed mesh's scene (visibility, previews)
        self._V0_seen = self._framed(self.V0)
        self.optimizer = torch.optim.Adam([parameterization.parameter], lr=config.lr)
        self.lr = config.lr
        self.rollbacks = 0
        self._render_times = {}  # render_views' own measurement of its backward pass

    @property
    def similarities(self) -> torch.Tensor:
        """(k,) the guidance's last similarity per target, or (0,) for a guidance that has none."""
        found = getattr(self.guidance, "similarities", None)
        return torch.zeros(0, device=self.device) if found is None else found

    def vertices(self) -> torch.Tensor:
        """Current vertices (n,3), differentiable in the parameter."""
        return self.parameterization.vertices()

    def _framed(self, V: torch.Tensor) -> torch.Tensor:
        return framed(V, self.cfg.recentre)

    def lr_at(self, t: int) -> float:
        """Step size of iteration t (see ``schedule.step_size``)."""
        return step_size(self.lr, t, self.cfg.iters, self.cfg.lr_decay)

    # --- one iteration ---------------------------------------------------------------------------
    def losses(self, V: torch.Tensor, views: Views, clock: Clock, J: torch.Tensor | None = None,
               pass_index: int = 0) -> dict[str, torch.Tensor]:
        """The loss terms of vertices V (n,3) seen from ``views``: {name: scalar tensor}, the
        guidance's terms, then the identity regulariser.

        Down the stages: the parameterisation's Jacobians, the views (with the source's, and which
        vertices the view-consistency views see, for a guidance that asks for them), the
        guidance's terms, then the identity regulariser on those Jacobians (J: given where they
        were taken before a step, for a later pass; pass_index: which pass, from 0)."""
        V = self._framed(V)
        J = self.parameterization.jacobians(V) if J is None else J
        g = self.guidance
        with clock("render_fwd"):
            renders = self.imaging.images(V, views.cameras, views.backgrounds, views.seeds, self._render_times,
                                          views.silhouette_weights)
            sources = self._source_images(views) if getattr(g, "uses_source", False) else None
            visibility = (tuple(self.renderer.visibility(V.detach(), views.cameras[i]) for i in views.vc_views)
                          if getattr(g, "uses_visibility", False) else ())
        rendered = RenderedViews(self.imaging.encoder_input(renders), views, sources, visibility, pass_index)
        terms = g.terms(rendered, clock)
        terms["identity"] = identity_loss(J)
        own = getattr(self.parameterization, "terms", None)  # a parameterisation's own regularisers
        if own is not None:
            terms.update(own())
        return terms

    @torch.no_grad()
    def _source_images(self, views: Views) -> torch.Tensor:
        """The source from the views' source cameras, as the guidance is shown it (no gradient)."""
        images = self.source_imaging.images(self._V0_seen, views.source_cameras or views.cameras, views.backgrounds,
                                            views.seeds)
        return self.imaging.encoder_input(images)

    def step(self, t: int) -> StepResult:
        """Iteration t: losses, gradients, one Adam step (rolled back if anything is not finite)."""
        for group in self.optimizer.param_groups:
            group["lr"] = self.lr_at(t)
        clock = Clock()
        with clock("solve"):
            V = self.vertices()
        Vd = V.detach()
        with clock("other"):
            views = iteration_views(self.cfg, t, _half_size(Vd), self.source_extent)
        losses = self.losses(V, views, clock)
        passes = self.guidance.passes
        # Later passes (Geometry in Style's): the vertices (and Jacobians) solved now, before any step,
        # each rendered again just before its own backward pass: Mitsuba's adjoint goes into the
        # positions its scene holds, so each render is backpropagated once, while it is the scene's.
        more = []
        for _ in range(1, passes):
            with clock("solve"):
                V_k = self.vertices()
                J_k = self.parameterization.jacobians(V_k)
            more.append((V_k, J_k.clone() if J_k.is_leaf else J_k))  # the leaf's values now, not after a step
        with clock("other"):
            weights = loss_weights(self.cfg)
            total = sum(weights[k] * v for k, v in losses.items())
            losses["total"] = total
            # one read from the device for every logged number
            numbers = torch.cat([torch.stack([v.detach().float() for v in losses.values()]),
                                 self.similarities]).tolist()
            values = dict(zip(losses, numbers))
            similarities = numbers[len(losses):]
        if not np.isfinite(values["total"]):
            return self._reject(t, values, clock, "loss")
        self._backward(V, total, clock)
        parameter = self.parameterization.parameter
        saved = (parameter.detach().clone(), copy.deepcopy(self.optimizer.state_dict()))
        with clock("optimizer"):
            self.optimizer.step()
        for k, (V_k, J_k) in enumerate(more, start=1):  # fresh noise each, a step each: g₁, then g₁ + g₂
            terms = self.losses(V_k, views, clock, J_k, pass_index=k)
            with clock("other"):
                total_k = sum(weights[name] * v for name, v in terms.items())
            self._backward(V_k, total_k, clock, zero=False)
            with clock("optimizer"):
                self.optimizer.step()
        with clock("solve"), torch.no_grad():  # one read: is the gradient, the parameter, the mesh finite
            grad_ok, param_ok, mesh_ok = torch.stack([torch.isfinite(parameter.grad).all(), torch.isfinite(parameter).all(),
                                                      torch.isfinite(self.vertices()).all()]).tolist()
        if not (grad_ok and param_ok and mesh_ok):
            with torch.no_grad():
                parameter.copy_(saved[0])
            self.optimizer.load_state_dict(saved[1])
            return self._reject(t, values, clock, "gradient" if not grad_ok else "parameters", Vd, saved[0])
        return StepResult(t, values, dict(clock.times), False, self.lr_at(t), Vd, similarities, saved[0])

    def _backward(self, V: torch.Tensor, total: torch.Tensor, clock: Clock, zero: bool = True) -> None:
        """One backward pass: the guidance, Mitsuba's adjoint per view, then the solve. V's gradient
        is complete between the last two, which splits the time into stages. zero : clear the
        gradients first (not between a render's passes, as in Geometry in Style's loop)."""
        if zero:
            self.optimizer.zero_grad(set_to_none=True)
        start, at_V = time.perf_counter(), []
        V.register_hook(lambda grad: at_V.append(time.perf_counter()))
        self._render_times.clear()
        total.backward()
        end = time.perf_counter()
        t_V = at_V[0] if at_V else end
        render_bwd = self._render_times.get("render_bwd", 0.0)
        clock.charge("guidance_bwd", t_V - start - render_bwd)
        clock.charge("render_bwd", render_bwd)
        clock.charge("solve", end - t_V)

    def _reject(self, t, values, clock, what, V=None, parameter=None) -> StepResult:
        """A non-finite step: nothing is applied, the step size is halved (V, parameter: the mesh the
        losses were computed on and the parameter it was solved from, when they were finite)."""
        self.rollbacks += 1
        self.lr *= 0.5  # step() gives the optimiser lr_at(t) from the next iteration on
        values = dict(values, rejected=what)
        return StepResult(t, values, dict(clock.times), True, self.lr_at(t), V, parameter=parameter)

    def rebase(self, parameterization, imaging, guidance, optimizer_state: dict | None = None) -> None:
        """Go on from a new rest shape (a remesh): its parameterisation (the parameter at its identity),
        image formation and guidance; Adam's state given moved onto it (``run.rebase.moved_state``),
        else fresh. The source's own views, the step size and the count of rolled-back steps stay."""
        self.parameterization, self.imaging, self.guidance = parameterization, imaging, guidance
        self.V0 = parameterization.V0
        self.renderer = imaging.renderer
        self.optimizer = torch.optim.Adam([parameterization.parameter], lr=self.cfg.lr)
        if optimizer_state is not None:
            self.optimizer.load_state_dict(optimizer_state)

    # --- state for checkpoints ---------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"parameter": self.parameterization.parameter.detach().clone(), "optimizer": self.optimizer.state_dict(),
                "lr": self.lr, "rollbacks": self.rollbacks}

    def load_state_dict(self, state: dict) -> None:
        with torch.no_grad():
            self.parameterization.parameter.copy_(state["parameter"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.lr = float(state["lr"])
        self.rollbacks = int(state["rollbacks"])
