"""Differentiable rendering of a deforming mesh with Mitsuba 3, bridged to torch.

A ``Renderer`` holds one Mitsuba scene (loaded from a scene XML in ``scenes/``, the mesh inserted
by code) and renders it from ``Camera``s, on the CPU (``llvm_ad_rgb``) or CUDA (``cuda_ad_rgb``).
Vertex positions come from a torch tensor and go into the scene once (``set_positions``) for
every render, adjoint and visibility query of them; images and gradients pass between Dr.Jit and
torch through DLPack, without a copy to the host. The ``direct_projective`` integrator gives
silhouette gradients.

Mitsuba's backward pass re-renders the *current* scene: each view's adjoint is taken with that
view's camera and background set. ``mideform.render.differentiable.render_views`` renders a
batch of views as one torch op (through ``dr.wrap``) whose backward sums the views' adjoints.
"""
from __future__ import annotations

import os
import tempfile

import numpy as np
import torch

from ..geometry.orientation import outward_faces
from .backend import mitsuba
from .backgrounds import random_background
from .cameras import Camera
from .scenes import DEFAULT_SCENE, SCENES_DIR, SceneError, check_scene_xml, scene_parameters, scene_path

BACKGROUND_SIZE = (64, 128)
# the face-ID buffer's side at least (the reference's render size): at a small render size most
# faces of a large mesh would fall between pixel centres and their vertices count as hidden
FACE_ID_RES = 512
# Mitsuba's projective integrators by class name: the ones --silhouette-views can take apart
_PROJECTIVE = {"DirectProjectiveIntegrator": "direct_projective", "PRBProjectiveIntegrator": "prb_projective"}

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
    scene : a scene XML, or the name of one in ``scenes/`` (``scene_path``; default ``scenes/default.xml``).
    res : image side in pixels; spp : samples per pixel for the image (``sppc``);
    sppp : samples for primary-visibility (silhouette) gradients.
    integrator : None (the scene's, normally ``direct_projective``) or a Mitsuba integrator type
        to use instead, e.g. ``"direct"`` (no silhouette gradients; for benchmarks).
    vertex_colors : optional (n,3) float in [0,1], attached as the mesh attribute ``vertex_color``
        (used by ``scenes/vertex_colors.xml``).
    device : "cpu" or "cuda" (Mitsuba's ``llvm_ad_rgb`` or ``cuda_ad_rgb``); None: the variant
        already in use, else cpu. Images, gradients and visibility come back as torch tensors on it.
    environment : False turns the scene's random-background environment (its envmap that reads
        ``$background``) black, for backgrounds composited in screen space: it then lights nothing.
    F's faces are turned outwards here, the one place a mesh is (``geometry.orientation.outward_faces``).
    """

    def __init__(self, V, F, scene=None, res: int = 224, spp: int = 8, sppp: int = 1, integrator=None,
                 vertex_colors=None, device: str | None = None, environment: bool = True):
        self.mi = mi = mitsuba(device)
        import drjit as dr

        from .backend import current_device

        self.dr = dr
        self.device = torch.device(current_device())
        self.res, self.spp, self.sppp = int(res), int(spp), int(sppp)
        if self.res < 1 or self.spp < 1 or self.sppp < 0:
            raise ValueError(f"res={res}, spp={spp}, sppp={sppp}: need res >= 1, spp >= 1, sppp >= 0")
        self.scene_path = scene_path(scene)
        check_scene_xml(self.scene_path)
        V = np.asarray(V, dtype=np.float32)
        # faces turned outwards: the projective integrator's silhouette gradients depend on it
        F = outward_faces(V, F).astype(np.uint32)
        self.n_verts = len(V)
        with tempfile.TemporaryDirectory(prefix="mideform-") as tmp:
            ply = os.path.join(tmp, "mesh.ply")
            bg = os.path.join(tmp, "background.pfm")  # not EXR: Mitsuba's EXR writer hangs on one Dr.Jit thread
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
        self._mesh = next(s for s in self.scene.shapes() if s.id() == "mesh")
        self.n_faces = len(F)
        self._faces = torch.from_numpy(F.astype(np.int64)).to(self.device)  # (m,3), the order of prim_index
        self.has_light = "light.to_world" in self.params
        # random backgrounds only where the scene asks for them (its envmap reads $background): a
        # user's own environment map, with a file name of its own, is kept in every view
        self.has_background = "background.data" in self.params and "background" in used
        if self.has_background and not environment:
            self.params["background.data"] = mi.TensorXf(np.zeros(self.params["background.data"].shape, np.float32))
            self.params.update()
            self.has_background = False
        self.integrator = None
        if integrator is not None:
            spec = {"type": integrator}
            if integrator.endswith("_projective"):
                spec.update(sppc=self.spp, sppp=self.sppp, sppi=0)
            self.integrator = mi.load_dict(spec)
        self._depth_integrator = None  # render_layers' aov integrator
        self._key = "mesh.vertex_positions"
        self._uploaded = None  # the torch tensor whose values the scene's mesh holds (kept alive)
        self._uploaded_version = None
        self._split = None  # (interior-only, silhouette-only) integrators, made on first use
        self.uploads = 0  # how many times vertex positions were sent to the scene (benchmarks, tests)

    # --- vertex positions ----------------------------------------------------------------------
    def set_positions(self, V) -> None:
        """Put vertices V (n,3) (torch tensor or array) into the scene, unless it holds them already.

        One upload (and one rebuild of the ray-tracing structure) serves every render, adjoint and
        visibility query of these positions: a step uploads once. The tensor is kept, so that its
        memory cannot be reused by another while the scene holds its values.
        """
        V = torch.as_tensor(V)
        if V.shape != (self.n_verts, 3):
            raise ValueError(f"V has shape {tuple(V.shape)}; this scene's mesh has ({self.n_verts}, 3)")
        V = V.detach()
        u = self._uploaded
        if (u is not None and u.data_ptr() == V.data_ptr() and u._version == self._uploaded_version
                and u.dtype == V.dtype and u.device == V.device and u.stride() == V.stride()):
            return
        self._upload(V)

    def _upload(self, V: torch.Tensor) -> None:
        # on the Dr.Jit device directly (DLPack): no trip through the host for a CUDA tensor
        self.hold_positions(self.mi.Float(V.to(dtype=torch.float32, device=self.device).reshape(-1).contiguous()), V)

    def hold_positions(self, positions, V: torch.Tensor) -> None:
        """Put the Dr.Jit array ``positions`` (3n,) into the scene as the mesh's vertex positions,
        gradients and all, as the values of the torch tensor V (n,3) (kept, so that
        ``set_positions(V)`` knows the scene holds it and its memory is not reused meanwhile)."""
        self.params[self._key] = positions
        self.params.update()
        self._uploaded, self._uploaded_version = V, V._version
        self.uploads += 1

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

        V : (n,3) float tensor (gradients flow back to it through ``render_views``). Returns
        (res, res, 3) float32 linear RGB on this renderer's device.
        """
        from .differentiable import render_views

        return render_views(self, torch.as_tensor(V), [camera], [background], [int(seed)])[0]

    def render_current(self, camera: Camera, background=None, seed: int = 0) -> torch.Tensor:
        """Render the positions ``set_positions`` put in the scene: (res, res, 3) float32 linear RGB,
        no gradients, on this renderer's device (a view of Dr.Jit's memory, no copy)."""
        self.set_view(camera, background)
        with self.dr.suspend_grad():
            img = self.integrator_in_use().render(self.scene, sensor=0, seed=int(seed), spp=0)
        return img.torch()[..., :3]

    def integrator_in_use(self):
        """The integrator renders use: the one given to the constructor, else the scene's."""
        return self.integrator if self.integrator is not None else self.scene.integrator()

    def split_integrators(self) -> tuple:
        """(interior-only, silhouette-only) ``direct_projective`` integrators at this renderer's spp,
        for ``--silhouette-views`` (made on first use)."""
        integrator = self.integrator_in_use()
        if self._split is None:
            plugin = _PROJECTIVE.get(type(integrator).__name__)
            if plugin is None:
                raise SceneError(f"{self.scene_path}: its integrator ({type(integrator).__name__}) cannot take the "
                                 "silhouette pass apart; use --silhouette-views 1")
            depth = {} if plugin == "direct_projective" else {"max_depth": int(integrator.max_depth)}
            self._split = tuple(self.mi.load_dict({"type": plugin, "sppc": c, "sppp": p, "sppi": 0, **depth})
                                for c, p in ((self.spp, 0), (0, self.sppp)))
        return self._split

    def render_layers(self, V, camera: Camera, background=None, seed: int = 0) -> dict[str, np.ndarray]:
        """Linear, unclamped layers of one view, for EXR files (no gradients).

        V : (n,3) float array. Returns {"rgb": (res,res,3), "alpha": (res,res), "depth": (res,res)}
        float32: radiance as rendered; depth the distance along the pixel's camera ray to the mesh
        (Mitsuba's ``aov`` integrator, one sample per pixel so that edges are not averaged with
        misses), 0 where the ray misses; alpha 1 where it hits, else 0.
        """
        mi = self.mi
        self.set_positions(torch.as_tensor(np.asarray(V), dtype=torch.float32))
        rgb = self.render_current(camera, background, seed)
        if self._depth_integrator is None:  # made on first use: most renderers never write EXRs
            self._depth_integrator = mi.load_dict({"type": "aov", "aovs": "dd.y:depth"})
        depth = np.array(mi.render(self.scene, self.params, integrator=self._depth_integrator, seed=int(seed),
                                   spp=1))[..., 0].astype(np.float32)
        return {"rgb": rgb.cpu().numpy().astype(np.float32), "alpha": (depth > 0).astype(np.float32), "depth": depth}

    # --- visibility ------------------------------------------------------------------------------
    def seen_faces(self, camera: Camera, res: int | None = None) -> torch.Tensor:
        """(m,) bool on this renderer's device: the faces that a ray through some pixel centre of a
        res² image hits first (default: ``FACE_ID_RES`` or the render's, the larger), from the
        positions in the scene. This is the reference's face-ID buffer, made exactly: Mitsuba's
        ``aov`` integrator is exact only with a box filter at one sample, and its miss reads 0,
        like face 0."""
        mi, dr = self.mi, self.dr
        res = int(res or max(self.res, FACE_ID_RES))
        self.set_view(camera)
        k = dr.arange(mi.UInt32, res * res)
        pixel = mi.Point2f((mi.Float(k % res) + 0.5) / res, (mi.Float(k // res) + 0.5) / res)
        with dr.suspend_grad():
            ray, _ = self.scene.sensors()[0].sample_ray(0.0, 0.5, pixel, mi.Point2f(0.5))
            si = self.scene.ray_intersect(ray)
            hit = si.is_valid() & (si.shape == mi.ShapePtr(self._mesh))
            face = mi.Int32(dr.select(hit, si.prim_index, self.n_faces))
        seen = torch.zeros(self.n_faces + 1, dtype=torch.bool, device=self.device)
        seen[face.torch().long()] = True  # misses land on the extra slot
        return seen[:-1]

    def visibility(self, V, camera: Camera, vertices: torch.Tensor | None = None):
        """Which vertices the camera sees, and where.

        V : (n,3) float tensor or array (put in the scene unless it holds them already);
        vertices : (k,) int64 indices of the vertices to test (None: all).
        Returns (visible (k,) bool, uv (k,2) float32 pixel coordinates, x right / y down), torch
        tensors on this renderer's device. A vertex is visible when one of its faces is seen at a pixel
        centre (``seen_faces``; the reference's rule, from its rasteriser's face IDs) and it projects
        inside the image. The reference gives a vertex seen but off the image in x coordinate 224
        (column 26, which wraps into the next row's token); here it is not seen.
        """
        V = torch.as_tensor(V)
        self.set_positions(V)
        V = V.detach().to(dtype=torch.float32, device=self.device)
        on_seen = torch.zeros(self.n_verts, dtype=torch.bool, device=self.device)
        on_seen[self._faces[self.seen_faces(camera)]] = True  # the corners of every seen face
        if vertices is not None:
            vertices = vertices.to(self.device)
            V, on_seen = V[vertices], on_seen[vertices]
        uv, depth = camera.project(V, self.res)
        inside = (depth > 0) & (uv >= 0).all(1) & (uv < self.res).all(1)
        return on_seen & inside, uv
