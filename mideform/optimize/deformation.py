"""The TextDeformer optimisation: Jacobians → Poisson → render → encoder → losses → Adam.

``Deformation`` holds what a run keeps between iterations (prefactored Poisson system, scene,
encoder, text embeddings, parameters, optimiser); ``Deformation.step(t)`` does one iteration.
Every iteration's random views come from ``default_rng([seed, t])``, so a run is reproducible and
a resumed run continues exactly as an uninterrupted one would.

Rendering is deferred: all views are rendered without gradients, the losses give image
gradients, and then each view's vertex gradient comes from Mitsuba's adjoint
(``Renderer.backward``), because Mitsuba's backward pass re-renders the *current* scene.
"""
from __future__ import annotations

import copy
import time
from collections import defaultdict
from dataclasses import dataclass

import numpy as np
import torch

from ..render.cameras import sample_cameras
from ..config import DeformConfig
from ..geometry.jacobians import gradient_operator, unstack
from ..guidance.losses import (
    clip_loss,
    close_view_pairs,
    delta_clip_loss,
    identity_loss,
    sample_tokens,
    view_consistency_loss,
)
from ..render.colour import linear_to_srgb
from ..geometry.poisson import PoissonSolver
from ..render.renderer import Renderer

__all__ = ["Deformation", "StepResult", "STAGES"]

STAGES = ("poisson", "render_fwd", "render_bwd", "encoder_fwd", "encoder_bwd", "vc_features", "optimizer", "other")


@dataclass
class StepResult:
    """One iteration: losses (floats), seconds per stage, and whether the step was rolled back."""

    iteration: int
    losses: dict
    times: dict
    rolled_back: bool = False
    lr: float = 0.0


class _Timer:
    def __init__(self):
        self.times = defaultdict(float)
        self._t = time.perf_counter()

    def lap(self, stage: str) -> None:
        now = time.perf_counter()
        self.times[stage] += now - self._t
        self._t = now


def _sparse_torch(G) -> torch.Tensor:
    G = G.tocoo()
    idx = torch.from_numpy(np.vstack([G.row, G.col]).astype(np.int64))
    return torch.sparse_coo_tensor(idx, torch.from_numpy(G.data).float(), G.shape, check_invariants=False).coalesce()


class Deformation:
    """State of one deformation run.

    Parameters
    ----------
    V : (n,3) float array, source vertices (normalised: bbox centred, longest side 2).
    F : (m,3) int array.
    config : DeformConfig.
    encoder : a loaded ``Encoder`` (see ``mideform.guidance.encoders``).
    """

    def __init__(self, V, F, config: DeformConfig, encoder):
        self.cfg = cfg = config
        self.V0 = torch.tensor(np.asarray(V), dtype=torch.float32)
        self.F = np.asarray(F, dtype=np.int64)
        self.solver = PoissonSolver(V, F)
        self.renderer = Renderer(V, F, scene=cfg.scene, res=cfg.res, spp=cfg.spp, sppp=cfg.sppp)
        self.encoder = encoder
        self.J0 = self.solver.source_jacobians(torch.float32)
        if cfg.param == "jacobians":
            self.param = self.J0.clone().requires_grad_(True)
        else:  # ablation: per-vertex offsets; J = G V for the identity regulariser
            self.param = torch.zeros_like(self.V0).requires_grad_(True)
            self._G = _sparse_torch(gradient_operator(V, F))
        with torch.no_grad():
            self.text_emb = encoder.encode_text([cfg.prompt])[0]
            self.base_emb = encoder.encode_text([cfg.base_prompt])[0] if cfg.base_prompt else None
        self.optimizer = torch.optim.Adam([self.param], lr=cfg.lr)
        self.lr = cfg.lr
        self.rollbacks = 0

    # --- parameterisation ---------------------------------------------------------------------
    def vertices(self) -> torch.Tensor:
        """Current vertices (n,3), differentiable in the parameters."""
        if self.cfg.param == "jacobians":
            return self.solver.solve(self.param)
        return self.V0 + self.param

    def jacobians(self, V: torch.Tensor) -> torch.Tensor:
        """Current Jacobians (m,3,3)."""
        if self.cfg.param == "jacobians":
            return self.param
        return unstack(torch.sparse.mm(self._G, V), len(self.F))

    # --- one iteration ---------------------------------------------------------------------------
    def views(self, t: int, extent: float):
        """The random cameras, backgrounds and Mitsuba seeds of iteration t (deterministic)."""
        rng = np.random.default_rng([self.cfg.seed, t])
        cams = sample_cameras(rng, self.cfg.views, extent=extent, framed=self.cfg.cameras == "framed",
                              elev_beta=self.cfg.elev_beta, flip=self.cfg.flip_views)
        bgs = [self.renderer.random_background(rng) for _ in cams]
        seeds = [int(x) for x in rng.integers(0, 2**31 - 2, size=len(cams))]
        return cams, bgs, seeds, rng

    def _vc_selection(self, cams, rng):
        """Which views get patch tokens this iteration, and which pairs of them to compare. Views the
        right way up are not paired with upside-down ones: their patch tokens differ by the turn."""
        k = len(cams)
        el = [c.elevation for c in cams]
        az = [c.azimuth for c in cams]
        flip = np.array([c.upside_down for c in cams])

        def same_way_up(pairs, views):
            """The pairs (indices into ``views``) whose two views are turned the same way."""
            return [(i, j) for i, j in pairs if flip[views[i]] == flip[views[j]]]

        if self.cfg.vc_views == 0 or self.cfg.vc_views >= k:
            return list(range(k)), same_way_up(close_view_pairs(el, az), range(k))
        # greedy: a random anchor and its nearest views, until vc_views are chosen
        d_az = np.abs((np.subtract.outer(az, az) + 180.0) % 360.0 - 180.0)
        dist = d_az + np.abs(np.subtract.outer(el, el)) + 1e3 * (flip[:, None] != flip[None, :])
        chosen = [int(rng.integers(k))]
        while len(chosen) < self.cfg.vc_views:
            rest = [i for i in range(k) if i not in chosen]
            chosen.append(min(rest, key=lambda i: dist[i, chosen].min()))
        chosen.sort()
        sel_el, sel_az = [el[i] for i in chosen], [az[i] for i in chosen]
        return chosen, same_way_up(close_view_pairs(sel_el, sel_az, max_elev=90.0, max_azim=90.0), chosen)

    def vc_active(self, t: int) -> bool:
        return self.cfg.vc and self.cfg.beta > 0 and self.cfg.views >= 2 and t % self.cfg.vc_every == 0

    def lr_at(self, t: int) -> float:
        """Step size of iteration t: ``lr`` (halved per rollback), then a cosine fall to 0 over the
        last ``lr_decay`` of the run, so the result is where the steps settle, not one jittery step."""
        n, d = self.cfg.iters, self.cfg.lr_decay
        start = n * (1.0 - d)
        if d <= 0 or t < start:
            return self.lr
        # a Python float: a numpy scalar in the optimizer's state would make the checkpoint unloadable
        return float(self.lr * 0.5 * (1.0 + np.cos(np.pi * (t + 1 - start) / (n - start + 1))))

    def step(self, t: int) -> StepResult:
        """Iteration t: losses, gradients, one Adam step (rolled back if anything is not finite)."""
        cfg, enc, r = self.cfg, self.encoder, self.renderer
        for group in self.optimizer.param_groups:
            group["lr"] = self.lr_at(t)
        timer = _Timer()
        V = self.vertices()
        Vd = V.detach()
        timer.lap("poisson")
        extent = float((Vd.max(0).values - Vd.min(0).values).max()) / 2.0
        cams, bgs, seeds, rng = self.views(t, extent)
        timer.lap("other")
        with torch.no_grad():
            imgs = [r.render(Vd, c, bg, seed=s) for c, bg, s in zip(cams, bgs, seeds)]
            use_delta = self.base_emb is not None and cfg.w_delta > 0
            srcs = [r.render(self.V0, c, bg, seed=s) for c, bg, s in zip(cams, bgs, seeds)] if use_delta else None
        timer.lap("render_fwd")
        x = torch.stack(imgs).permute(0, 3, 1, 2).contiguous().requires_grad_(True)  # (b,3,H,W) linear
        xin = linear_to_srgb(x)
        losses = {}
        vc_on = self.vc_active(t)
        sel, pairs, tokens, emb = [], [], None, None
        if vc_on:
            sel, pairs = self._vc_selection(cams, rng)
            if cfg.vc_stride == enc.patch_size and len(sel) == len(cams):
                emb, tokens = enc.encode_image_and_tokens(xin, cfg.vc_stride)  # one pass for both
        if emb is None:
            emb = enc.encode_image(xin)
        losses["clip"] = clip_loss(emb, self.text_emb)
        if use_delta:
            with torch.no_grad():
                src_emb = enc.encode_image(linear_to_srgb(torch.stack(srcs).permute(0, 3, 1, 2)))
            losses["delta_clip"] = delta_clip_loss(emb, src_emb, self.text_emb, self.base_emb)
        losses["identity"] = identity_loss(self.jacobians(V), self.J0)
        timer.lap("encoder_fwd")
        if vc_on:
            if tokens is None:
                tokens = enc.patch_tokens(xin[sel], cfg.vc_stride)
            else:
                tokens = tokens[sel]
            timer.lap("encoder_fwd")  # the token pass is encoder time; visibility and sampling below
            feats, vis = [], []
            for k, i in enumerate(sel):
                visible, uv = r.visibility(Vd.numpy(), cams[i])
                feats.append(sample_tokens(tokens[k], torch.from_numpy(uv).float(), cfg.res, enc.patch_size,
                                           cfg.vc_stride, enc.input_size))
                vis.append(visible)
            losses["view_consistency"] = view_consistency_loss(feats, vis, pairs)
            timer.lap("vc_features")
        weights = {"clip": cfg.w_clip, "delta_clip": cfg.w_delta, "identity": cfg.alpha, "view_consistency": cfg.beta}
        total = sum(weights[k] * v for k, v in losses.items())
        losses["total"] = total
        values = {k: float(v.detach()) for k, v in losses.items()}
        if not np.isfinite(values["total"]):
            return self._reject(t, values, timer, "loss")
        self.optimizer.zero_grad(set_to_none=True)
        total.backward()  # image gradients (and the identity term's parameter gradient)
        timer.lap("encoder_bwd")
        grad_V = torch.zeros_like(Vd)
        for i, (c, bg, s) in enumerate(zip(cams, bgs, seeds)):
            grad_V += r.backward(Vd, c, x.grad[i].permute(1, 2, 0), bg, seed=s)
        timer.lap("render_bwd")
        V.backward(grad_V)  # through the Poisson solve (or the vertex offsets)
        timer.lap("poisson")
        if not torch.isfinite(self.param.grad).all():
            return self._reject(t, values, timer, "gradient")
        saved = (self.param.detach().clone(), copy.deepcopy(self.optimizer.state_dict()))
        self.optimizer.step()
        timer.lap("optimizer")
        with torch.no_grad():
            ok = torch.isfinite(self.param).all() and torch.isfinite(self.vertices()).all()
        timer.lap("poisson")
        if not ok:
            with torch.no_grad():
                self.param.copy_(saved[0])
            self.optimizer.load_state_dict(saved[1])
            return self._reject(t, values, timer, "parameters")
        return StepResult(t, values, dict(timer.times), False, self.lr_at(t))

    def _reject(self, t, values, timer, what) -> StepResult:
        """A non-finite step: nothing is applied, the step size is halved."""
        self.rollbacks += 1
        self.lr *= 0.5  # step() gives the optimiser lr_at(t) from the next iteration on
        values = dict(values, rejected=what)
        return StepResult(t, values, dict(timer.times), True, self.lr_at(t))

    # --- state for checkpoints ---------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"param": self.param.detach().clone(), "optimizer": self.optimizer.state_dict(),
                "lr": self.lr, "rollbacks": self.rollbacks}

    def load_state_dict(self, state: dict) -> None:
        with torch.no_grad():
            self.param.copy_(state["param"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.lr = float(state["lr"])
        self.rollbacks = int(state["rollbacks"])
