"""Recipes: inheritance, struct-checked overrides, ablations differ only where the paper says."""

import pytest
from omegaconf import OmegaConf

from meshret.config import diff_keys, list_recipes, load_recipe, to_plain
from meshret.errors import ConfigError

META = {"description", "name"}
ABLATIONS = {
    "ablation_cls": {"field.proximal_ratio"},
    "ablation_far": {"field.proximal_ratio"},
    "ablation_dm": {"field.type", "losses.dmi", "losses.dm"},
    "ablation_phi": {"layout.type"},
    "ablation_l": {"layout.type"},
    "proximal_100": {"field.proximal_ratio"},
    "proximal_75": {"field.proximal_ratio"},
    "proximal_50": set(),  # the paper's default ratio: identical to meshret
    "proximal_25": {"field.proximal_ratio"},
    "proximal_0": {"field.proximal_ratio"},
    "meshret_clean": {"field.clean", "losses.penetration"},
}


def test_all_recipes_load():
    names = list_recipes()
    for n in ["meshret", "quickstart", "mixamo", "meshret_clean", *ABLATIONS]:
        assert n in names
        load_recipe(n)


@pytest.mark.parametrize("name", sorted(ABLATIONS))
def test_ablation_differs_only_in_its_keys(name):
    base = to_plain(load_recipe("meshret"))
    abl = to_plain(load_recipe(name))
    assert diff_keys(base, abl) - META == ABLATIONS[name]


def test_ablation_values():
    assert load_recipe("ablation_cls").field.proximal_ratio == 1.0
    assert load_recipe("ablation_far").field.proximal_ratio == 0.0
    dm = load_recipe("ablation_dm")
    assert dm.field.type == "distance_matrix" and dm.losses.dm.type == "dm" and dm.losses.dmi is None
    from meshret.losses import LossSet

    assert set(LossSet(to_plain(dm.losses)).losses) == {"rec", "dm", "adv", "ef"}
    assert "clean" not in dm.field or dm.field.clean is False


def test_type_change_replaces_the_node(tmp_path):
    # a child node with another type does not inherit the base node's keys
    base = tmp_path / "base.yaml"
    base.write_text("field: {type: dmi, L: 20, only_dmi: 1}\n")
    child = tmp_path / "child.yaml"
    child.write_text("_base_: base\nfield: {type: distance_matrix, L: 8}\n")
    cfg = load_recipe(str(child))
    assert OmegaConf.to_container(cfg.field) == {"type": "distance_matrix", "L": 8}


def test_override_and_typo():
    cfg = load_recipe("meshret", ["field.L=8", "trainer.max_epochs=2"])
    assert cfg.field.L == 8 and cfg.trainer.max_epochs == 2
    with pytest.raises(ConfigError, match=r"field\.proximal_ratoi.*proximal_ratio"):
        load_recipe("meshret", ["field.proximal_ratoi=0.3"])
    with pytest.raises(ConfigError, match="quickstrat.*quickstart"):
        load_recipe("quickstrat")
    cfg = load_recipe("meshret", ["+trainer.limit_test_batches=2"])
    assert cfg.trainer.limit_test_batches == 2


def test_cli_type_swap_drops_old_keys():
    cfg = load_recipe("meshret", ["field.type=distance_matrix"])
    assert OmegaConf.to_container(cfg.field) == {"type": "distance_matrix"}


def test_unknown_component_names_the_near_miss():
    from meshret.registry import FIELDS

    with pytest.raises(ConfigError, match="distance_matrx.*distance_matrix"):
        FIELDS.build({"type": "distance_matrx"}, path="field")
