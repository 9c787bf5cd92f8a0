"""The loss interface and :class:`LossSet`.

Every loss is an ``nn.Module`` built from the LOSSES registry with a ``weight`` keyword; its
``forward(ctx)`` reads named entries of a context dict and returns the *unweighted* scalar.
:class:`LossSet` applies the weights, sums, and returns the values for logging. Each loss lists the
context keys it reads in ``keys``; a missing key fails with a :class:`~meshret.errors.ConfigError`
naming the loss, the key, and the keys the context has.
"""

from __future__ import annotations

from typing import Any, Mapping

import torch
from torch import nn

from ..errors import ConfigError
from ..registry import LOSSES, _to_plain

#: The paper's loss recipe: λ_rec 1, λ_dmi 5, λ_adv 1, λ_ef 1.
PAPER_LOSSES: dict[str, dict] = {
    "rec": {"type": "rec", "weight": 1.0},
    "dmi": {"type": "dmi", "weight": 5.0},
    "adv": {"type": "adv", "weight": 1.0},
    "ef": {"type": "ef", "weight": 1.0},
}


class Loss(nn.Module):
    """Base class: ``weight`` plus the context keys the loss reads."""

    keys: tuple[str, ...] = ()

    def __init__(self, weight: float = 1.0):
        super().__init__()
        self.weight = float(weight)

    def get(self, ctx: Mapping[str, Any], key: str):
        if key not in ctx:
            name = getattr(self, "name", type(self).__name__)
            raise ConfigError(
                f"loss {name!r} needs ctx[{key!r}] (it reads {list(self.keys)}); the context has {sorted(ctx)}")
        return ctx[key]

    def forward(self, ctx: Mapping[str, Any]) -> torch.Tensor:  # pragma: no cover - interface
        raise NotImplementedError


class LossSet(nn.Module):
    """Losses built from a recipe ``{name: {type: ..., weight: ..., **kwargs}}``.

    ``type`` defaults to the entry's name, and a bare number is a weight: ``{rec: 1, dmi: 5}``
    works. A weight of 0 turns an inherited loss off (it is not built, so its context keys are not
    needed). ``forward(ctx)`` returns ``(total, logs)``; ``logs`` holds, detached, ``name`` (the
    unweighted value), ``name/weighted`` and ``total``.
    """

    def __init__(self, recipe: Mapping[str, Any] | None = None):
        super().__init__()
        recipe = _to_plain(PAPER_LOSSES if recipe is None else recipe)
        if not isinstance(recipe, Mapping) or not recipe:
            raise ConfigError(f"losses: expected a mapping {{name: {{type, weight}}}}, got {recipe!r}")
        losses = {}
        for name, node in recipe.items():
            if node is None:  # ``name: null`` drops a loss the base recipe has
                continue
            if isinstance(node, (int, float)) and not isinstance(node, bool):
                node = {"weight": float(node)}
            elif isinstance(node, str):
                node = {"type": node}
            node = {"type": name, **dict(node)}
            if float(node.get("weight", 1.0)) == 0.0:
                continue
            loss = LOSSES.build(node, path=f"losses.{name}")
            loss.name = name
            losses[name] = loss
        if not losses:
            raise ConfigError("losses: every loss has weight 0; at least one must train the network")
        self.losses = nn.ModuleDict(losses)

    @property
    def keys(self) -> set[str]:
        """Every context key some loss of the set reads."""
        return {k for loss in self.losses.values() for k in loss.keys}

    def forward(self, ctx: Mapping[str, Any]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        total = None
        logs: dict[str, torch.Tensor] = {}
        for name, loss in self.losses.items():
            value = loss(ctx)
            weighted = loss.weight * value
            total = weighted if total is None else total + weighted
            logs[name] = value.detach()
            logs[f"{name}/weighted"] = weighted.detach()
        logs["total"] = total.detach()
        return total, logs
