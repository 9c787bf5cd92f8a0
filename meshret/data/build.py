"""The DataModule of a recipe: its ``data`` node (dataset, split, loader settings), ``layout`` and ``seed``."""

from __future__ import annotations

from ..errors import ConfigError


def make_datamodule(recipe: dict):
    """A :class:`~meshret.data.datamodule.RetargetDataModule` from a plain resolved recipe.

    Raises:
        ConfigError: a ``data`` key the DataModule does not take.
    """
    from .datamodule import RetargetDataModule

    d = dict(recipe["data"])
    try:
        return RetargetDataModule(dataset=d.pop("dataset"), split=d.pop("split", None), layout=recipe.get("layout", "paper"),
                                  seed=int(recipe.get("seed", 0)), **d)
    except TypeError as exc:
        raise ConfigError(f"data: {exc}") from exc
