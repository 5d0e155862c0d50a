"""The total loss: the guidance's terms and the identity regulariser, each with its weight.

    total = Σ_terms weight·term,  the identity term α·mean((J − I)²)

The terms are declared where they are computed: each guidance's in its ``GuidanceKind.terms``,
a parameterisation's own regularisers in its ``ParameterizationKind.terms``, the identity
regulariser here (every parameterisation's, added by the deformation).
"""
from __future__ import annotations

import torch

from ..guidance.guidance import GUIDANCES, LossTerm, guidance_parts
from ..parameterization.parameterization import PARAMETERIZATIONS

__all__ = ["IDENTITY", "identity_loss", "loss_terms", "loss_names", "loss_weights"]

IDENTITY = LossTerm("identity", "alpha", "identity regulariser: mean over the 9·m entries of (J − I)²")


def identity_loss(J: torch.Tensor) -> torch.Tensor:
    """Mean over all 9·m entries of (J − I)², the reference's ``((J − I)**2).mean()``. J : (m,3,3) -> scalar.
    At the source it is 1/9, the normal columns' (nnᵀ)², since J₀ = G V₀ = I − nnᵀ."""
    return (J - torch.eye(3, dtype=J.dtype, device=J.device)).square().mean()


def loss_terms() -> tuple[LossTerm, ...]:
    """Every term a run can log: each registered guidance's, in the registry's order, the identity,
    then each parameterisation's own."""
    return (tuple(t for kind in GUIDANCES.entries() for t in kind.terms) + (IDENTITY,)
            + tuple(t for kind in PARAMETERIZATIONS.entries() for t in kind.terms))


def loss_names() -> tuple[str, ...]:
    return tuple(t.name for t in loss_terms())


def loss_weights(config) -> dict[str, float]:
    """{term name: its weight} for the terms of ``config``'s run (its guidances' and the identity),
    read from a ``DeformConfig`` (a term's weight is the setting it names, or a number)."""
    terms = [t for kind in guidance_parts(config) for t in kind.terms] + [IDENTITY, *PARAMETERIZATIONS[config.param].terms]
    return {t.name: t.weight_in(config) for t in terms}
