"""The TextDeformer optimisation: Jacobians → Poisson → render → encoder → losses → Adam.

``Deformation`` holds what a run keeps between iterations: the parameterisation (prefactored
Poisson system and the parameter), the scene, the encoder with its text embeddings, the
optimiser and the step size (halved at each rollback). ``Deformation.step(t)`` does one
iteration with the views ``iteration_views(config, t, extent, source_extent)``; the chain rule from the loss
to the parameter is one ``loss.backward()``, through ``render_views``' Mitsuba adjoint and the
Poisson solve's prefactored backward.
"""
from __future__ import annotations

import contextlib
import copy
import time
from dataclasses import dataclass

import numpy as np
import torch

from ..config import DeformConfig
from ..guidance.losses import (
    clip_loss,
    delta_clip_loss,
    identity_loss,
    loss_weights,
    nearest_tokens,
    view_consistency_loss,
)
from ..guidance.targets import ImageTargets
from ..render.backend import resolve_device
from ..render.formation import ImageFormation
from .constraints import Constraints
from .parameterization import make_parameterization
from .schedule import step_size
from .views import Views, iteration_views

__all__ = ["Deformation", "StepResult", "STAGES", "encoder_precision"]


def _half_size(V: torch.Tensor) -> float:
    """Half the longest side of the bounding box of V (n,3): the extent that frames the views."""
    return float((V.max(0).values - V.min(0).values).max()) / 2.0


STAGES = ("poisson", "render_fwd", "render_bwd", "encoder_fwd", "encoder_bwd", "vc_features", "optimizer", "other")


def encoder_precision(requested: str, device: str) -> str:
    """The encoder arithmetic for ``--precision requested`` on ``device``: auto is fp16 on CUDA
    (the reference runs CLIP in half precision there), bf16 on a CPU with native bfloat16
    (AVX-512 BF16 or AMX; about twice as fast as fp32 there), else fp32."""
    if requested != "auto":
        return requested
    if device == "cuda":
        return "fp16"
    return "bf16" if torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported() else "fp32"


def _batch(images, size: int) -> torch.Tensor:
    """Pictures [(3,H,W)] resized to the encoder's input as renders are, (k,3,size,size)."""
    return torch.cat([torch.nn.functional.interpolate(im[None], size=(size, size), mode="bicubic",
                                                      antialias=True, align_corners=False) for im in images])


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


class _Timer:
    """Seconds per stage; ``lap`` charges the time since the last lap to a stage."""

    def __init__(self):
        self.times = {}
        self._t = time.perf_counter()

    def lap(self, stage: str) -> None:
        now = time.perf_counter()
        self.times[stage] = self.times.get(stage, 0.0) + now - self._t
        self._t = now

    def charge(self, stage: str, seconds: float) -> None:
        """Add ``seconds`` measured elsewhere to ``stage``, and start the next lap now."""
        self.times[stage] = self.times.get(stage, 0.0) + seconds
        self._t = time.perf_counter()


class Deformation:
    """State of one deformation run.

    Parameters
    ----------
    V : (n,3) float array, source vertices (normalised: bbox centred, longest side 2).
    F : (m,3) int array.
    config : DeformConfig.
    encoder : a loaded ``Encoder`` (see ``mideform.guidance.encoders``).
    constraints : ``Constraints`` (region, anchors, symmetry), or None for none.
    images : ``ImageTargets`` read from ``--image-prompt`` / ``--base-image`` (None: none).
    device : "cpu" or "cuda", where every tensor of a step lives and Mitsuba renders (None:
        ``resolve_device(config.device)``). The encoder is moved there.

    Targets are the text prompts then the pictures, weighted by ``config.target_weights``: the
    similarity and directional losses are Σ wₖ·lossₖ over them (the directional one over the
    targets that have a direction: text ones with a base prompt, every picture).
    """

    def __init__(self, V, F, config: DeformConfig, encoder, constraints: Constraints | None = None,
                 images: ImageTargets | None = None, device: str | None = None):
        self.cfg = cfg = config
        self.device_name = device or resolve_device(cfg.device)[0]
        self.device = dev = torch.device(self.device_name)
        self.precision = encoder_precision(cfg.precision, self.device_name)
        self.V0 = torch.tensor(np.asarray(V), dtype=torch.float32, device=dev)
        self.source_extent = _half_size(self.V0)
        self.F = np.asarray(F, dtype=np.int64)
        self.param = make_parameterization(cfg.param, V, F, constraints, device=dev)
        kw = dict(scene=cfg.scene, res=cfg.res, spp=cfg.spp, sppp=cfg.sppp, device=self.device_name,
                  background=cfg.background, tone=cfg.tone)
        self.imaging = ImageFormation(V, F, **kw)
        self.renderer = self.imaging.renderer  # the deformed mesh's scene (visibility, previews)
        # the source mesh in scenes of its own: its positions go in once, never rebuilt
        self.source_imaging = ImageFormation(V, F, **kw)
        self._V0_seen = self._framed(self.V0)
        self.source_imaging.set_positions(self._V0_seen)
        self.encoder = encoder.to(dev)
        images = images or ImageTargets()
        with torch.no_grad():
            texts = encoder.encode_text(list(cfg.prompt)) if cfg.prompt else None
            pics = (encoder.encode_image(_batch([im.to(dev) for im in images.images], encoder.input_size))
                    if images.images else None)
            self.target_embs = torch.cat([e for e in (texts, pics) if e is not None]).float()  # (k, d)
            self.base_emb = encoder.encode_text([cfg.base_prompt])[0].float() if cfg.base_prompt else None
            self.base_image_emb = (encoder.encode_image(_batch([images.base.to(dev)], encoder.input_size))[0].float()
                                   if images.base is not None else None)
        self.n_text = len(cfg.prompt)
        self.weights = torch.tensor(cfg.target_weights, dtype=torch.float32, device=dev)
        # which targets have a direction for ΔCLIP: text ones with a base prompt, and every picture
        has_dir = [self.base_emb is not None] * self.n_text + [True] * (len(self.target_embs) - self.n_text)
        self._directional = [k for k, d in enumerate(has_dir) if d and cfg.target_weights[k] > 0]
        # view consistency on a fixed random subset of at most vc_max_vertices vertices
        n = len(self.V0)
        cap = cfg.vc_max_vertices
        keep = np.arange(n) if cap == 0 or n <= cap else np.sort(np.random.default_rng(cfg.seed).choice(n, cap, replace=False))
        self.vc_vertices = torch.from_numpy(keep).to(dev)
        self.similarities = torch.zeros(0)  # (k,) per target, the last step's mean cosine of the views to it
        self.optimizer = torch.optim.Adam([self.param.parameter], lr=cfg.lr)
        self.lr = cfg.lr
        self.rollbacks = 0
        self._render_times = {}  # render_views' own measurement of its backward pass

    def vertices(self) -> torch.Tensor:
        """Current vertices (n,3), differentiable in the parameter."""
        return self.param.vertices()

    def _framed(self, V: torch.Tensor) -> torch.Tensor:
        """V (n,3) as the cameras see it: re-centred on its vertex mean with ``recentre`` (the
        reference's; differentiable), else as it is."""
        return V - V.mean(0) if self.cfg.recentre else V

    def lr_at(self, t: int) -> float:
        """Step size of iteration t (see ``schedule.step_size``)."""
        return step_size(self.lr, t, self.cfg.iters, self.cfg.lr_decay)

    # --- one iteration ---------------------------------------------------------------------------
    def losses(self, V: torch.Tensor, views: Views, timer: _Timer) -> dict[str, torch.Tensor]:
        """The loss terms of vertices V (n,3) seen from ``views``: {name: scalar tensor}."""
        cfg, enc = self.cfg, self.encoder
        timer.lap("other")
        V = self._framed(V)
        images = self.imaging.images(V, views.cameras, views.backgrounds, views.seeds, self._render_times,
                                     views.silhouette_weights)
        use_delta = bool(self._directional) and cfg.w_delta > 0
        with torch.no_grad():
            srcs = (self.source_imaging.images(self._V0_seen, views.source_cameras or views.cameras,
                                               views.backgrounds, views.seeds)
                    if use_delta else None)
        timer.lap("render_fwd")
        xin = self.imaging.encoder_input(images)  # (b,3,H,W)
        losses = {}
        sel, tokens, emb = list(views.vc_views), None, None
        with self._autocast():
            if sel and cfg.vc_stride == enc.patch_size and len(sel) == len(views):
                emb, tokens = enc.encode_image_and_tokens(xin, cfg.vc_stride)  # one pass for both
            if emb is None:
                emb = enc.encode_image(xin)
            if use_delta:
                with torch.no_grad():
                    src_emb = enc.encode_image(self.imaging.encoder_input(srcs)).float()
        emb = emb.float()
        per_target = torch.stack([clip_loss(emb, t) for t in self.target_embs])  # (k,)
        self.similarities = -per_target.detach()
        losses["clip"] = (self.weights * per_target).sum()
        if use_delta:
            losses["delta_clip"] = self._delta(emb, src_emb)
        losses["identity"] = identity_loss(self.param.jacobians(V))
        timer.lap("encoder_fwd")
        if sel:
            with self._autocast():
                tokens = enc.patch_tokens(xin[sel], cfg.vc_stride) if tokens is None else tokens[sel]
            tokens = tokens.float()
        if sel:
            timer.lap("encoder_fwd")  # the token pass is encoder time; visibility and token lookup below
            Vd, keep = V.detach(), self.vc_vertices
            index, vis = [], []
            for k, i in enumerate(sel):
                visible, uv = self.renderer.visibility(Vd, views.cameras[i], vertices=keep)
                index.append(nearest_tokens(uv, cfg.res, enc.patch_size, cfg.vc_stride, enc.input_size,
                                            tuple(tokens.shape[1:3])))
                vis.append(visible)
            losses["view_consistency"] = view_consistency_loss(tokens, torch.stack(index), torch.stack(vis),
                                                               list(views.vc_pairs))
            timer.lap("vc_features")
        return losses

    def _autocast(self):
        """The encoder's arithmetic (``precision``): autocast to bf16 / fp16, or nothing for fp32."""
        if self.precision == "fp32":
            return contextlib.nullcontext()
        dtype = torch.bfloat16 if self.precision == "bf16" else torch.float16
        return torch.autocast(self.device.type, dtype=dtype)

    def _delta(self, emb: torch.Tensor, src_emb: torch.Tensor) -> torch.Tensor:
        """Σ wₖ·ΔCLIPₖ / Σ wₖ over the targets with a direction. Text targets run text to text
        (from the base prompt); pictures run image to image, from ``--base-image`` or from the
        source's render in each view (a text base would measure CLIP's image-text gap instead)."""
        normalize_first = self.cfg.delta_order == "normalized"
        terms, w = [], []
        for k in self._directional:
            if k < self.n_text:
                start = self.base_emb
            else:
                start = self.base_image_emb if self.base_image_emb is not None else src_emb
            terms.append(delta_clip_loss(emb, src_emb, self.target_embs[k], start, eps=self.cfg.delta_softening,
                                         normalize_first=normalize_first))
            w.append(self.weights[k])
        w = torch.stack(w)
        return (w * torch.stack(terms)).sum() / w.sum()

    def step(self, t: int) -> StepResult:
        """Iteration t: losses, gradients, one Adam step (rolled back if anything is not finite)."""
        for group in self.optimizer.param_groups:
            group["lr"] = self.lr_at(t)
        timer = _Timer()
        V = self.vertices()
        timer.lap("poisson")
        Vd = V.detach()
        extent = _half_size(Vd)
        views = iteration_views(self.cfg, t, extent, self.source_extent)
        losses = self.losses(V, views, timer)
        weights = loss_weights(self.cfg)
        total = sum(weights[k] * v for k, v in losses.items())
        losses["total"] = total
        # one read from the device for every logged number
        numbers = torch.cat([torch.stack([v.detach().float() for v in losses.values()]), self.similarities]).tolist()
        values = dict(zip(losses, numbers))
        similarities = numbers[len(losses):]
        if not np.isfinite(values["total"]):
            return self._reject(t, values, timer, "loss")
        self.optimizer.zero_grad(set_to_none=True)
        # one backward pass: the encoder, Mitsuba's adjoint per view, then the Poisson solve; V's
        # gradient is complete between the last two, which splits the time into stages
        timer.lap("other")
        start, at_V = time.perf_counter(), []

        def mark(grad):
            at_V.append(time.perf_counter())

        V.register_hook(mark)
        self._render_times.clear()
        total.backward()
        end = time.perf_counter()
        t_V = at_V[0] if at_V else end
        render_bwd = self._render_times.get("render_bwd", 0.0)
        timer.charge("encoder_bwd", t_V - start - render_bwd)
        timer.charge("render_bwd", render_bwd)
        timer.charge("poisson", end - t_V)
        param = self.param.parameter
        saved = (param.detach().clone(), copy.deepcopy(self.optimizer.state_dict()))
        self.optimizer.step()
        timer.lap("optimizer")
        with torch.no_grad():  # one read: is the gradient, the parameter, the mesh finite
            grad_ok, param_ok, mesh_ok = torch.stack([torch.isfinite(param.grad).all(), torch.isfinite(param).all(),
                                                      torch.isfinite(self.vertices()).all()]).tolist()
        timer.lap("poisson")
        if not (grad_ok and param_ok and mesh_ok):
            with torch.no_grad():
                param.copy_(saved[0])
            self.optimizer.load_state_dict(saved[1])
            return self._reject(t, values, timer, "gradient" if not grad_ok else "parameters", Vd)
        return StepResult(t, values, dict(timer.times), False, self.lr_at(t), Vd, similarities, saved[0])

    def _reject(self, t, values, timer, what, V=None) -> StepResult:
        """A non-finite step: nothing is applied, the step size is halved."""
        self.rollbacks += 1
        self.lr *= 0.5  # step() gives the optimiser lr_at(t) from the next iteration on
        values = dict(values, rejected=what)
        return StepResult(t, values, dict(timer.times), True, self.lr_at(t), V)

    # --- state for checkpoints ---------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"param": self.param.parameter.detach().clone(), "optimizer": self.optimizer.state_dict(),
                "lr": self.lr, "rollbacks": self.rollbacks}

    def load_state_dict(self, state: dict) -> None:
        with torch.no_grad():
            self.param.parameter.copy_(state["param"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.lr = float(state["lr"])
        self.rollbacks = int(state["rollbacks"])

