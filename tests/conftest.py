"""Fixtures shared by the test modules.

The 16 TextDeformer test meshes live outside the repository, in ``../shared/meshes``; a user's
clone does not have them, so tests that need them skip there.
"""
from __future__ import annotations

from pathlib import Path

import pytest

SHARED_MESHES = Path(__file__).resolve().parents[2] / "shared" / "meshes"


def shared_mesh_paths() -> list[Path]:
    """Sorted paths of the shared test meshes (``*.obj``); an empty list where they are absent."""
    if not SHARED_MESHES.is_dir():
        return []
    return sorted(SHARED_MESHES.glob("*.obj"))


@pytest.fixture(scope="session")
def shared_meshes() -> Path:
    """The folder of shared test meshes; skips the test where it is absent."""
    if not SHARED_MESHES.is_dir():
        pytest.skip(f"shared test meshes not found at {SHARED_MESHES} (absent in a user's clone)")
    return SHARED_MESHES


def pytest_addoption(parser):
    parser.addoption("--all", action="store_true", default=False,
                     help="run the slow tests too (end-to-end runs, training, notebooks, Dask, the wheel, "
                          "probes, quality); CI runs them")


def pytest_collection_modifyitems(config, items):
    """Without --all (and without an explicit -m), tests marked slow are deselected."""
    if config.getoption("--all") or config.option.markexpr:
        return
    slow = [item for item in items if item.get_closest_marker("slow")]
    if slow:
        config.hook.pytest_deselected(items=slow)
        items[:] = [item for item in items if not item.get_closest_marker("slow")]


def adjoint(renderer, V, views, W, silhouette_weights=None):
    """The vertex gradient (n,3) of Σ_k ⟨W[k], render of view k⟩, through ``render_views``.

    views : [(camera, background, seed)]; W : (k,res,res,3) image weights.
    """
    import torch

    from mideform.render.differentiable import render_views

    Vt = torch.as_tensor(V, dtype=torch.float32).detach().clone().requires_grad_(True)
    cams, bgs, seeds = zip(*views)
    images = render_views(renderer, Vt, cams, bgs, seeds, silhouette_weights=silhouette_weights)
    return torch.autograd.grad((images * W).sum(), Vt)[0]


def vertex_run(tmp_path, V, F):
    """A one-iteration ``--param vertices`` run of the mesh (V, F), written to tmp_path/cubes.obj,
    in tmp_path/run: returns (the input's path, its checkpoint dict) for a test to set offsets in."""
    import torch

    from mideform.cli import main
    from mideform.io import write_obj

    path = tmp_path / "cubes.obj"
    write_obj(path, V, F)
    assert main(["deform", str(path), "--prompt", "a cube", "--preset", "tiny", "--iters", "1", "--res", "16",
                 "--views", "2", "--param", "vertices", "--out", str(tmp_path / "run"), "--no-images", "--quiet"]) == 0
    return path, torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)


@pytest.fixture
def sphere_obj(tmp_path):
    """tmp_path/sphere.obj: a level-2 icosphere (162 vertices, 320 faces)."""
    from mideform.geometry.shapes import icosphere
    from mideform.io import write_obj

    V, F = icosphere(2)
    path = tmp_path / "sphere.obj"
    write_obj(path, V, F)
    return path


def interrupt_at(monkeypatch, iteration: int):
    """Make every run stop with Ctrl-C when it reaches ``iteration`` (0-based); returns a function
    that undoes it, for the resume that follows."""
    from mideform.optimize.deformation import Deformation

    real_step = Deformation.step

    def interrupted(self, t):
        if t == iteration:
            raise KeyboardInterrupt
        return real_step(self, t)

    monkeypatch.setattr(Deformation, "step", interrupted)
    return lambda: monkeypatch.setattr(Deformation, "step", real_step)
