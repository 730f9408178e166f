"""Object augmentation at the feature level (the thesis's future work, Ossandón 2023 sec. 7).

During training an object's feature is replaced, with probability ``p``, by the feature of
another object of the same mpcat40 category drawn from the same batch (any agent, any slot):
"a chair" may become "an armchair" or "a dining chair", so the agent cannot memorise the
exact objects of the training houses.
"""

from __future__ import annotations

import torch


def swap_same_category(features: torch.Tensor, category: torch.Tensor, mask: torch.Tensor, p: float,
                       generator: torch.Generator | None = None) -> torch.Tensor:
    """``features`` (B, N, F) with each real object, at rate ``p``, given a same-category object's feature."""
    if p <= 0.0:
        return features
    b, n, f = features.shape
    flat = features.reshape(b * n, f)  # (B*N, F)
    cat = category.reshape(-1)  # (B*N,)
    real = mask.reshape(-1)  # (B*N,)
    hit = real & (torch.rand(b * n, generator=generator, device=features.device) < p)  # (B*N,)
    source = torch.arange(b * n, device=features.device)  # (B*N,) where each slot takes its feature
    for c in torch.unique(cat[hit]).tolist():
        pool = torch.nonzero(real & (cat == c)).squeeze(-1)  # (P,) same-category objects
        slots = torch.nonzero(hit & (cat == c)).squeeze(-1)  # (S,)
        pick = torch.randint(len(pool), (len(slots),), generator=generator, device=features.device)
        source[slots] = pool[pick]
    return flat[source].reshape(b, n, f)  # (B, N, F)
