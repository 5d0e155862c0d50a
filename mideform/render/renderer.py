"""Differentiable rendering of a deforming mesh with Mitsuba 3 (``llvm_ad_rgb``), bridged to torch.

A ``Renderer`` holds one Mitsuba scene (loaded from a scene XML in ``scenes/``, the mesh inserted
by code) and renders it from ``Camera``s. Vertex positions come from a torch tensor; gradients flow
back through ``dr.wrap`` with the ``direct_projective`` integrator, so silhouettes contribute.

Mitsuba's backward pass re-renders the *current* scene: call ``.backward()`` on what depends on a
view before rendering the next one. ``mideform.render.differentiable.render_views`` renders a batch
of views as one torch op whose backward calls ``Renderer.backward`` per view.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import torch

from ..geometry.orientation import outward_faces
from .backend import mitsuba
from .backgrounds import random_background
from .cameras import Camera
from .scenes import DEFAULT_SCENE, SCENES_DIR, SceneError, check_scene_xml, scene_parameters

BACKGROUND_SIZE = (64, 128)

__all__ = ["Renderer", "SceneError", "DEFAULT_SCENE", "SCENES_DIR", "BACKGROUND_SIZE"]


def _envmap_data(img: np.ndarray) -> np.ndarray:
    """(h,w,3) lat-long image -> the padded (h+1, w+2, 3) layout Mitsuba's envmap stores."""
    padded = np.concatenate([img[:, -1:], img, img[:, :1]], axis=1)
    return np.ascontiguousarray(np.concatenate([padded, padded[-1:]], axis=0))


class Renderer:
    """One Mitsuba scene with a mesh whose vertices come from torch.

    Parameters
    ----------
    V : (n,3) float array, initial vertex positions (the mesh is written once to a temporary PLY).
    F : (m,3) int array.
    scene : path of a scene XML (default ``scenes/default.xml``).
    res : image side in pixels; spp : samples per pixel for the image (``sppc``);
    sppp : samples for primary-visibility (silhouette) gradients.
    integrator : None (the scene's, normally ``direct_projective``) or a Mitsuba integrator type
        to use instead, e.g. ``"direct"`` (no silhouette gradients; for benchmarks).
    vertex_colors : optional (n,3) float in [0,1], attached as the mesh attribute ``vertex_color``
        (used by ``scenes/vertex_colors.xml``).
    """

    def __init__(self, V, F, scene=None, res: int = 224, spp: int = 8, sppp: int = 1, integrator=None,
                 vertex_colors=None):
        self.mi = mi = mitsuba()
        import drjit as dr

        self.dr = dr
        self.res, self.spp, self.sppp = int(res), int(spp), int(sppp)
        if self.res < 1 or self.spp < 1 or self.sppp < 0:
            raise ValueError(f"res={res}, spp={spp}, sppp={sppp}: need res >= 1, spp >= 1, sppp >= 0")
        self.scene_path = Path(scene) if scene is not None else DEFAULT_SCENE
        check_scene_xml(self.scene_path)
        V = np.asarray(V, dtype=np.float32)
        # faces turned outwards: the projective integrator's silhouette gradients depend on it
        F = outward_faces(V, F).astype(np.uint32)
        self.n_verts = len(V)
        with tempfile.TemporaryDirectory(prefix="mideform-") as tmp:
            ply = os.path.join(tmp, "mesh.ply")
            bg = os.path.join(tmp, "background.exr")
            mesh = mi.Mesh("mesh", len(V), len(F))
            p = mi.traverse(mesh)
            p["vertex_positions"] = mi.Float(V.ravel())
            p["faces"] = mi.UInt(F.ravel())
            p.update()
            mesh.write_ply(ply)
            mi.Bitmap(np.full(BACKGROUND_SIZE + (3,), 0.5, np.float32)).write(bg)
            offered = dict(mesh=ply, background=bg, res=str(self.res), spp=str(self.spp), sppp=str(self.sppp))
            # Mitsuba rejects parameters a file does not use: pass only the ones it names
            used = scene_parameters(self.scene_path)
            kwargs = {k: v for k, v in offered.items() if k in used}
            try:
                self.scene = mi.load_file(str(self.scene_path), **kwargs)
            except Exception as exc:
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                raise SceneError(f"{self.scene_path}: Mitsuba cannot load it: {first}") from None
        if vertex_colors is not None:
            shape = next(s for s in self.scene.shapes() if s.id() == "mesh")
            shape.add_attribute("vertex_color", 3, np.asarray(vertex_colors, dtype=np.float32).ravel().tolist())
        self.params = mi.traverse(self.scene)
        self.has_light = "light.to_world" in self.params
        # random backgrounds only where the scene asks for them (its envmap reads $background): a
        # user's own environment map, with a file name of its own, is kept in every view
        self.has_background = "background.data" in self.params and "background" in used
        self.integrator = None
        if integrator is not None:
            spec = {"type": integrator}
            if integrator.endswith("_projective"):
                spec.update(sppc=self.spp, sppp=self.sppp, sppi=0)
            self.integrator = mi.load_dict(spec)
        self._depth_integrator = None  # render_layers' aov integrator
        self._key = "mesh.vertex_positions"
        self._channels = self.scene.sensors()[0].film().base_channels_count()  # 4 for an rgba film

        @dr.wrap(source="torch", target="drjit")
        def _render(positions, seed):
            self.params[self._key] = mi.Float(dr.ravel(positions))
            self.params.update()
            kw = {} if self.integrator is None else {"integrator": self.integrator}
            return mi.render(self.scene, self.params, seed=seed, seed_grad=seed + 1, **kw)

        self._render = _render

    # --- per-view state -----------------------------------------------------------------------
    def set_view(self, camera: Camera, background: np.ndarray | None = None) -> None:
        """Point the sensor, the light and the background at one view.

        background : (h,w,3) float in [0,1] lat-long image or None (keep the current one).
        """
        mi, p = self.mi, self.params
        p["sensor.to_world"] = mi.ScalarTransform4f(camera.to_world())
        p["sensor.x_fov"] = float(camera.fov)
        if self.has_light:
            d = np.asarray(camera.light_dir, dtype=np.float64)
            up = np.array([0.0, 1.0, 0.0]) if abs(d[1]) < 0.99 else np.array([1.0, 0.0, 0.0])
            p["light.to_world"] = mi.ScalarTransform4f().look_at(origin=[0, 0, 0], target=d.tolist(), up=up.tolist())
        if background is not None and self.has_background:
            p["background.data"] = mi.TensorXf(_envmap_data(np.asarray(background, dtype=np.float32)))
        p.update()

    def random_background(self, rng: np.random.Generator, kind=None) -> np.ndarray:
        """A random background of the size this scene's envmap uses, (h,w,3)."""
        return random_background(rng, kind, BACKGROUND_SIZE)

    # --- rendering ------------------------------------------------------------------------------
    def render(self, V: torch.Tensor, camera: Camera, background=None, seed: int = 0) -> torch.Tensor:
        """Render the mesh with vertices V from ``camera``.

        V : (n,3) float tensor (gradients flow back to it). Returns (res, res, 3) float32 linear RGB.
        """
        if V.shape != (self.n_verts, 3):
            raise ValueError(f"V has shape {tuple(V.shape)}; this scene's mesh has ({self.n_verts}, 3)")
        self.set_view(camera, background)
        img = self._render(V.float().contiguous(), int(seed))
        return img[..., :3]

    def render_layers(self, V, camera: Camera, background=None, seed: int = 0) -> dict[str, np.ndarray]:
        """Linear, unclamped layers of one view, for EXR files (no gradients).

        V : (n,3) float array. Returns {"rgb": (res,res,3), "alpha": (res,res), "depth": (res,res)}
        float32: radiance as rendered; depth the distance along the pixel's camera ray to the mesh
        (Mitsuba's ``aov`` integrator, one sample per pixel so that edges are not averaged with
        misses), 0 where the ray misses; alpha 1 where it hits, else 0.
        """
        mi = self.mi
        with torch.no_grad():
            rgb = self.render(torch.as_tensor(np.asarray(V), dtype=torch.float32), camera, background, seed)
        if self._depth_integrator is None:  # made on first use: most renderers never write EXRs
            self._depth_integrator = mi.load_dict({"type": "aov", "aovs": "dd.y:depth"})
        depth = np.array(mi.render(self.scene, self.params, integrator=self._depth_integrator, seed=int(seed),
                                   spp=1))[..., 0].astype(np.float32)
        return {"rgb": rgb.numpy().astype(np.float32), "alpha": (depth > 0).astype(np.float32), "depth": depth}

    def backward(self, V, camera: Camera, grad_image: torch.Tensor, background=None, seed: int = 0) -> torch.Tensor:
        """Vertex gradient of ⟨grad_image, render(V, camera, background, seed)⟩, without a forward pass.

        The adjoint of ``render`` for deferred backpropagation: render all views first (no grad),
        get image gradients from the losses, then call this per view. Same seeds, same estimate
        as ``render(...).backward(grad_image)``. V : (n,3); grad_image : (res,res,3) -> (n,3) float32.
        """
        mi, dr = self.mi, self.dr
        self.set_view(camera, background)
        pos = mi.Float(np.asarray(torch.as_tensor(V).detach().cpu(), dtype=np.float32).ravel())
        dr.enable_grad(pos)
        self.params[self._key] = pos
        self.params.update()
        g = np.zeros((self.res, self.res, self._channels), np.float32)
        g[..., :3] = np.asarray(grad_image.detach().cpu(), dtype=np.float32)
        integrator = self.integrator if self.integrator is not None else self.scene.integrator()
        integrator.render_backward(self.scene, self.params, mi.TensorXf(g), sensor=0, seed=int(seed) + 1, spp=0)
        grad = torch.from_numpy(np.array(dr.grad(pos)).reshape(-1, 3))
        dr.disable_grad(pos)
        return grad

    # --- visibility ------------------------------------------------------------------------------
    def visibility(self, V: np.ndarray, camera: Camera, eps: float = 1e-3):
        """Which vertices the camera sees, and where.

        V : (n,3) float array (the positions currently in the scene are replaced by these).
        Returns (visible (n,) bool, uv (n,2) float pixel coordinates, x right / y down).
        A vertex is visible when it projects inside the image and a ray from the camera to it
        hits the mesh no nearer than the vertex itself (up to ``eps`` × its distance).
        """
        mi = self.mi
        V = np.asarray(V, dtype=np.float64)
        self.params[self._key] = mi.Float(V.astype(np.float32).ravel())
        self.params.update()
        uv, depth = camera.project(V, self.res)
        o = camera.origin
        d = V - o
        dist = np.linalg.norm(d, axis=1)
        d = d / dist[:, None]
        ray = mi.Ray3f(mi.Point3f(*[mi.Float(np.full(len(V), c, np.float32)) for c in o]),
                       mi.Vector3f(*[mi.Float(d[:, i].astype(np.float32)) for i in range(3)]))
        si = self.scene.ray_intersect(ray)
        t = np.array(si.t)
        inside = (depth > 0) & (uv >= 0).all(1) & (uv < self.res).all(1)
        visible = inside & (t >= dist * (1 - eps))
        return visible, uv
