"""Every shipped recipe through the real CLI (``meshret fit``) on tiny data, plus resume and checkpoints."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from meshret.config import list_recipes
from tests.conftest import SHARED_DATA, TINY_DATA, TINY_MODEL, TINY_TRAINER

ROOT = Path(__file__).resolve().parents[1]


def run_cli(args, env_root, tmp_path, check=True, timeout=600):
    import os

    env = dict(os.environ, MESHRET_DATA=str(env_root), WANDB_MODE=os.environ.get("WANDB_MODE", "disabled"),
               OMP_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, "-m", "meshret", *args], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=timeout)
    if check and proc.returncode != 0:
        raise AssertionError(f"meshret {' '.join(args)} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return proc


def tiny(recipe, run_dir, extra=()):
    data = list(TINY_DATA)
    if recipe.startswith("pretrained"):  # its dataset combines real folders: the tiny procedural one replaces it
        data = ["data.dataset.type=procedural"] + [("+" + x) if x.startswith("data.dataset.") else x for x in data]
    if recipe == "mixamo":
        data = [f"data.dataset.root={SHARED_DATA / 'mixamo'}", "+data.dataset.max_frames=60",
                "+data.dataset.characters=[Mousey,Sporty_Granny,Mutant,Goblin_D_Shareyko]",
                "data.batch_size=2", "data.window=8", "data.epoch_length=4", "data.val_per_split=2"]
    model = list(TINY_MODEL)
    if recipe.startswith("pretrained"):  # the light network has no PointNet stack
        model = [m for m in model if not m.startswith("model.pointnet_layers=")]
    if recipe in ("pretrained_after_stage", "pretrained_two_pass", "pretrained_grid", "pretrained_ik",
                  "pretrained_shapes", "pretrained_grid_vertex"):  # they start from the bundled weights, which a tiny network cannot take
        model.append("init_weights=null")
    return ["fit", f"recipe={recipe}", *data, *model, *TINY_TRAINER, f"run_dir={run_dir}", *extra]


@pytest.fixture(scope="module")
def recipe_fits(tiny_data_root, tmp_path_factory):
    """Every shipped recipe's tiny ``meshret fit``, each its own process (one thread), two at a time on
    the 2-core machine: {recipe: (folder, completed process)}; each test below reads its own."""
    from concurrent.futures import ThreadPoolExecutor

    recipes = [r for r in list_recipes() if r != "mixamo" or (SHARED_DATA / "mixamo").exists()]
    folders = {r: tmp_path_factory.mktemp(f"fit-{r}") for r in recipes}
    with ThreadPoolExecutor(2) as pool:
        procs = dict(zip(recipes, pool.map(
            lambda r: run_cli(tiny(r, folders[r] / "runs"), tiny_data_root, folders[r], check=False), recipes)))
    return {r: (folders[r], procs[r]) for r in recipes}


@pytest.mark.slow
@pytest.mark.parametrize("recipe", list_recipes())
def test_every_recipe_trains_through_the_cli(recipe, recipe_fits):
    if recipe == "mixamo" and not (SHARED_DATA / "mixamo").exists():
        pytest.skip("needs ../shared/data/mixamo")
    tmp_path, proc = recipe_fits[recipe]
    assert proc.returncode == 0, f"meshret fit recipe={recipe} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    assert "field:" in proc.stdout  # the resolved recipe is printed
    runs = list((tmp_path / "runs").iterdir())
    assert len(runs) == 1
    run = runs[0]
    assert (run / "recipe.yaml").exists()
    ckpt = run / "checkpoints" / "last.ckpt"
    data = torch.load(ckpt, weights_only=True)  # plain containers only
    assert data["meshret"]["recipe"]["name"] == recipe
    metrics = json.loads((run / "metrics.json").read_text())
    assert any(k.startswith("train/") for k in metrics)


def test_typo_in_recipe_key_fails_with_near_miss(tiny_data_root, tmp_path):
    proc = run_cli(["fit", "recipe=quickstart", "feild.L=4"], tiny_data_root, tmp_path, check=False)
    assert proc.returncode == 2
    assert "feild" in proc.stderr and "field" in proc.stderr


@pytest.mark.slow
def test_init_weights_starts_a_new_run_from_earlier_weights(tiny_data_root, tmp_path):
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(2) as pool:  # the first run and the refused one are independent: side by side
        later_bad = pool.submit(run_cli, tiny("quickstart", tmp_path / "d", ["init_weights=pretrained"]),
                                tiny_data_root, tmp_path, check=False)  # the bundled light network does not fit quickstart's
        first = run_cli(tiny("quickstart", tmp_path / "a"), tiny_data_root, tmp_path)
        bad = later_bad.result()
    assert first.returncode == 0
    ckpt = next((tmp_path / "a").iterdir()) / "checkpoints" / "last.ckpt"
    # learning rates 0: the second run's weights are exactly the ones it started from (had it ignored
    # init_weights, they would be the seed's initialisation, which the first run trained away from)
    run_cli(tiny("quickstart", tmp_path / "b", [f"init_weights={ckpt}", "optim.lr=0", "optim.disc_lr=0"]),
            tiny_data_root, tmp_path)
    second = next((tmp_path / "b").iterdir()) / "checkpoints" / "last.ckpt"
    a = torch.load(ckpt, weights_only=True)["state_dict"]
    b = torch.load(second, weights_only=True)["state_dict"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert bad.returncode == 2 and "init_weights:" in bad.stderr and "does not fit" in bad.stderr
    assert "Traceback" not in bad.stderr and not (tmp_path / "d").exists()


@pytest.mark.slow
def test_a_checkpoint_of_the_network_after_the_placement_retargets_through_the_cli(recipe_fits, tmp_path):
    """``meshret retarget --ckpt`` a ``pretrained_after_stage`` run: the placement on Copy, then the network
    (meshret.retarget): the hips and legs stay Copy's, the arms are placed (not Copy's)."""
    import meshret
    from meshret.skeleton import JOINT_INDEX

    if not (SHARED_DATA / "mixamo").exists():
        pytest.skip("needs ../shared/data/mixamo")
    run = next((recipe_fits["pretrained_after_stage"][0] / "runs").iterdir())
    files = ["--motion", str(SHARED_DATA / "mixamo" / "motions" / "Mousey" / "Angry.bvh"),
             "--source", str(SHARED_DATA / "mixamo" / "characters" / "Mousey.npz"),
             "--target", str(SHARED_DATA / "mixamo" / "characters" / "Warrok_W_Kurniawan.npz")]
    outs = {}
    for name, ckpt in (("model", run / "checkpoints" / "last.ckpt"), ("copy", "none")):
        outs[name] = tmp_path / f"{name}.bvh"
        proc = run_cli(["retarget", "--ckpt", str(ckpt), *files, "--out", str(outs[name])], tmp_path, tmp_path)
        assert outs[name].exists(), proc.stderr[-2000:]
    model, copy = (meshret.load_motion(outs[k]) for k in ("model", "copy"))
    assert model.num_frames == copy.num_frames >= 1150
    legs = [JOINT_INDEX[j] for j in ("Hips", "Spine", "LeftUpLeg", "RightLeg")]
    arms = [JOINT_INDEX[j] for j in ("LeftArm", "RightForeArm")]
    assert (model.rotations[:, legs] - copy.rotations[:, legs]).abs().max() < 1e-3
    assert (model.rotations[:, arms] - copy.rotations[:, arms]).abs().max() > 1e-2


def test_reshaped_bodies_train_as_targets_through_the_cli(tiny_data_root, tmp_path):
    """A recipe file on ``pretrained_shapes`` whose dataset is the tiny procedural one plus two of its
    bodies reshaped: ``meshret fit`` trains, and the reshaped bodies are among the run's characters."""
    from meshret.data.library import procedural

    names = procedural(n_characters=4, variations=1, workers=1, progress=False).character_names
    recipe = tmp_path / "shapes.yaml"
    recipe.write_text(
        "_base_: pretrained_shapes\n"
        "data:\n  dataset:\n    type: combined\n    parts:\n"
        "      - {type: procedural, n_characters: 4, variations: 1, workers: 1}\n"
        f"      - {{type: reshaped, of: [{names[0]}, {names[1]}], variants: 1, seed: 2}}\n"
        f"  split: {{unseen_characters: [{names[3]}], unseen_motions: 0.2, seed: 0}}\n"
        "  batch_size: 2\n  window: 8\n  epoch_length: 4\n  val_per_split: 2\n")
    model = [m for m in TINY_MODEL if not m.startswith("model.pointnet_layers=")] + ["init_weights=null"]
    proc = run_cli(["fit", f"recipe={recipe}", *model, *TINY_TRAINER, f"run_dir={tmp_path / 'runs'}"],
                   tiny_data_root, tmp_path)
    run = next((tmp_path / "runs").iterdir())
    assert (run / "checkpoints" / "last.ckpt").exists() and "reshaped" in proc.stdout
    # the run's own resolved recipe gives training targets that include the reshaped bodies
    from omegaconf import OmegaConf

    from meshret.data.build import make_datamodule

    dm = make_datamodule(OmegaConf.to_container(OmegaConf.load(run / "recipe.yaml"), resolve=True))
    dm.setup()
    targets = [dm.library.character_names[t] for t in dm.train_set.targets]
    assert {f"{names[0]}~0", f"{names[1]}~0"} <= set(targets) and names[3] not in targets
