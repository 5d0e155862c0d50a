"""What the optimiser moves: the parameterisation interface and the registry of the kinds a run
can name (``--param``).

A parameterisation (``Parameterization``) holds ``parameter`` (the leaf tensor Adam updates),
``vertices()`` (n,3), differentiable in it, ``jacobians(V)`` (k,3,3) of the k free faces for the
identity regulariser, ``source_jacobians`` J₀ = G V₀ (m,3,3), ``V0``, ``constraints`` and
``vertices_at(parameter, s)``, the mesh at strength s (0: the source, 1: the parameter's own),
where s is one number or one per element of its ``strength_domain``
(``geometry.strength_domain``: how ``geometry.backoff`` moves a result back only where it
crosses itself), ``linear`` (whether the mesh at strength s is the straight line
V₀ + s·(V − V₀)) and ``report()`` for summary.json. All honour the run's ``Constraints``: fixed
vertices stay where they are and displacements stay mirror-symmetric.

Each kind is a ``ParameterizationKind`` in ``PARAMETERIZATIONS``, in a module of its own:
``jacobians`` (TextDeformer), ``vertices`` (``offsets.py``, the ablation) and ``normals``
(Geometry in Style). ``build_parameterization`` builds any of them the same way, for a run
(``run.assemble``) and for ``apply``.
"""
from __future__ import annotations

# torch and the solvers are imported where they are used, so that reading the settings (config,
# ``mideform --help``) imports neither

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any, Callable, Protocol

import numpy as np

from ..options import Registry

if TYPE_CHECKING:  # annotations only
    import torch
    from .constraints import Constraints

__all__ = ["Parameterization", "ParameterizationKind", "PARAMETERIZATIONS", "register_parameterization",
           "build_parameterization", "settings_of", "poisson_parts", "per_element", "free_gradients", "free_faces", "sparse_torch"]


class Parameterization(Protocol):
    """The interface every kind has (module docstring)."""

    parameter: torch.Tensor
    V0: torch.Tensor
    source_jacobians: torch.Tensor
    constraints: Constraints
    strength_domain: Any
    linear: bool

    def vertices(self) -> torch.Tensor: ...

    def jacobians(self, V: torch.Tensor) -> torch.Tensor: ...

    def vertices_at(self, parameter: torch.Tensor, strength) -> np.ndarray: ...

    def report(self) -> dict: ...


@dataclass(frozen=True)
class ParameterizationKind:
    """A parameterisation a run can name with ``--param``.

    build : (V0 (n,3) float array, F (m,3) int, constraints or None, device, G the (3m, n) gradient
        operator of (V0, F), settings or None) -> a ``Parameterization``, its system built and
        prefactored once.
    settings : a frozen dataclass of its settings (fields of ``DeformConfig``), or None.
    check : cfg -> None, raising ``ConfigError`` for its settings that do not go together with
        the run's (run when it is the run's ``param``).
    terms : the ``LossTerm``s of its own regularisers, which its objects compute in ``terms()``
        ({name: scalar tensor}), beside the identity term every kind has.
    """

    name: str
    help: str
    build: Callable[..., Parameterization]
    settings: type | None = None
    check: Callable[[Any], None] | None = None
    terms: tuple = ()


PARAMETERIZATIONS = Registry("parameterisation")


def register_parameterization(kind: ParameterizationKind) -> ParameterizationKind:
    """Enter a parameterisation in ``PARAMETERIZATIONS`` (``--param NAME`` then chooses it)."""
    return PARAMETERIZATIONS.register(kind)


def settings_of(kind: str, config) -> dict:
    """{setting: value} of the kind's own settings, read from a ``DeformConfig``."""
    entry = PARAMETERIZATIONS[kind]
    return {} if entry.settings is None else {f.name: getattr(config, f.name) for f in fields(entry.settings)}


def build_parameterization(kind: str, V0, F, constraints: Constraints | None = None, device=None, **settings):
    """The parameterisation named ``kind`` of the source mesh (V0 (n,3) float array in the unit frame,
    F (m,3) int), with the constraints' fixed vertices, free faces and symmetry (none by default),
    its tensors and solve on ``device`` (default cpu). settings : its own settings by name (the
    rest at their defaults), e.g. ``normals_lambda=16``; a run passes ``settings_of(kind, cfg)``."""
    import torch

    from ..geometry.jacobians import gradient_operator

    entry = PARAMETERIZATIONS[kind]
    if settings and entry.settings is None:
        raise TypeError(f"--param {kind} has no settings; got {', '.join(settings)}")
    own = None if entry.settings is None else entry.settings(**settings)
    V0 = np.asarray(V0)
    G = gradient_operator(np.asarray(V0, dtype=np.float64), np.asarray(F, dtype=np.int64))  # once, for solve and field
    return entry.build(V0, F, constraints, torch.device(device or "cpu"), G, own)


def poisson_parts(V0, F, constraints, device, G):
    """The prefactored Poisson solve of the source (the constraints' fixed vertices held) and V0 as a
    float32 tensor on ``device``: what the Jacobians and the offsets are built from."""
    import torch

    from ..geometry.poisson import PoissonSolver

    fixed = None if constraints is None else constraints.fixed
    solver = PoissonSolver(V0, F, fixed=fixed, device=device, G=G)
    return solver, torch.tensor(np.asarray(V0), dtype=torch.float32, device=device)


def per_element(strength, count: int, what: str) -> np.ndarray:
    """A strength as a float64 array: a 0-d one for a number, else (count,)."""
    s = np.asarray(strength, dtype=np.float64)
    if s.ndim and s.shape != (count,):
        raise ValueError(f"strength has shape {s.shape}; give one number or one per {what} ({count},)")
    return s


def free_gradients(G: torch.Tensor, V: torch.Tensor, n_faces: int, free: torch.Tensor | None) -> torch.Tensor:
    """J = G V (the per-face gradients of V (n,3), G the sparse (3m, n) operator) on the free faces, (k,3,3)."""
    import torch

    from ..geometry.jacobians import unstack

    J = unstack(torch.sparse.mm(G, V), n_faces)
    return J if free is None else J[free]


def free_faces(constraints: Constraints, device) -> torch.Tensor | None:
    """The free faces' indices (k,) int64 on ``device`` (no mask to count on the host each step),
    or None when every face is free."""
    import torch

    free = constraints.free_faces
    return None if free.all() else torch.from_numpy(np.flatnonzero(free)).to(device)


def sparse_torch(G) -> torch.Tensor:
    """A scipy sparse matrix as a float32 torch sparse COO tensor."""
    import torch

    G = G.tocoo()
    idx = torch.from_numpy(np.vstack([G.row, G.col]).astype(np.int64))
    return torch.sparse_coo_tensor(idx, torch.from_numpy(G.data).float(), G.shape, check_invariants=False).coalesce()
