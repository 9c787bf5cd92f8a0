"""The bundled network: plain weights, used without --ckpt, and better than Copy on a procedural batch."""

import pytest
import torch

from meshret.retarget import PRETRAINED_WEIGHTS
from tests.conftest import TINY_DATA

pytestmark = pytest.mark.skipif(not PRETRAINED_WEIGHTS.exists(), reason="this checkout has no bundled weights")


def test_bundled_weights_are_plain_and_small():
    data = torch.load(PRETRAINED_WEIGHTS, weights_only=True)
    assert data["meshret"]["recipe"]["name"] == "pretrained"
    assert set(data) == {"meshret", "state_dict"}  # weights and recipe only: no optimiser state
    assert PRETRAINED_WEIGHTS.stat().st_size <= 15 * 2 ** 20


@pytest.fixture(scope="module")
def procedural_batch(tiny_data_root):
    from meshret.config import load_recipe, to_plain
    from meshret.data.datamodule import collate
    from meshret.training import make_datamodule

    recipe = to_plain(load_recipe("quickstart", [*TINY_DATA, "data.window=30", "data.p_same=0.0",
                                                 "data.split.unseen_characters=0.0", "data.split.unseen_motions=0.0"]))
    recipe["layout"] = {"type": "paper"}
    dm = make_datamodule(recipe)
    dm.setup("fit")
    return dm, collate([dm.train_set[i] for i in range(12)])


def test_bundled_network_beats_copy_on_a_procedural_batch(procedural_batch):
    from meshret.retarget import Retargeter, load_checkpoint
    from meshret.task import MeshRetTask

    dm, batch = procedural_batch
    data = load_checkpoint(PRETRAINED_WEIGHTS)
    task = MeshRetTask(data["meshret"]["recipe"])
    task.load_state_dict(data["state_dict"])
    task.eval()
    # the Lightning-free network `meshret retarget` runs holds the same weights
    inference = Retargeter.pretrained().task
    assert type(inference).__name__ == "RetargetNetwork"
    own = inference.net.state_dict()
    assert own.keys() == task.net.state_dict().keys()
    assert all(torch.equal(own[k], v) for k, v in task.net.state_dict().items())
    task.bank = dm.bank
    task.attach_characters(dm.library.characters[n] for n in dm.bank.names)
    with torch.no_grad():
        ctx = task.loss_context(batch)
        copy_ctx = dict(ctx, q_pred=batch["q_src"])
        from meshret.rotations import rotation_6d_to_matrix
        from meshret.sensors import pose_sensors
        from meshret.skeleton import CANONICAL_PARENTS

        tgt = ctx["tgt"]
        copy_ctx["posed_pred"] = pose_sensors(tgt["sensors"], tgt["sensor_weights"], rotation_6d_to_matrix(batch["q_src"]),
                                              ctx["root_pred"], tgt["offsets"], CANONICAL_PARENTS)
        from meshret.metrics import contact_error

        def error(posed):  # appendix B's contact error pooled over the batch items
            total, count = 0.0, 0
            for b in range(posed.shape[0]):
                e, k = contact_error(ctx["posed_src"][b, :, :, 0], posed[b, :, :, 0], task._hand_sensors,
                                     task._body_sensors, ctx["src"]["sensor_valid"][b], tgt["sensor_valid"][b],
                                     ctx["src"]["arm_radius"][b], tgt["arm_radius"][b])
                total, count = total + float(e) * int(k), count + int(k)
            return total, count

        e_net, n = error(ctx["posed_pred"])
        e_copy, n_copy = error(copy_ctx["posed_pred"])
    assert n == n_copy > 0
    assert e_net / n < 0.9 * e_copy / n_copy
    # the network corrects only the arms: hips, spine, head and legs keep Copy's rotations exactly
    from meshret.nets.light import ARM_JOINTS
    from meshret.skeleton import JOINT_INDEX

    others = [j for j in range(22) if j not in [JOINT_INDEX[a] for a in ARM_JOINTS]]
    assert torch.equal(ctx["q_pred"][:, :, others], batch["q_src"][:, :, others])


def test_retarget_without_ckpt_uses_the_bundled_network(tmp_path, tiny_data_root):
    """The real CLI on files a user could have: two generated characters written as animated GLBs."""
    import subprocess
    import sys

    import meshret
    from meshret.io.gltf import write_gltf_animation
    from meshret.procedural.build import data_root, load_index, load_procedural_character, load_procedural_clips

    folder = next(data_root().glob("procedural-*"))
    names = [c["name"] for c in load_index(folder)["characters"]][:2]
    src, tgt = (load_procedural_character(folder, n) for n in names)
    clip = load_procedural_clips(folder, src.name)["clips"][0]
    motion = meshret.Motion(clip["root"], clip["rotations"], 30.0, list(meshret.CANONICAL_JOINTS), name="clip")
    write_gltf_animation(tmp_path / "src.glb", src, motion)
    write_gltf_animation(tmp_path / "tgt.glb", tgt, motion.slice(0, 2))
    proc = subprocess.run([sys.executable, "-m", "meshret", "retarget", "--motion", str(tmp_path / "src.glb"),
                           "--target", str(tmp_path / "tgt.glb"), "--out", str(tmp_path / "out.bvh")],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = meshret.load_motion(tmp_path / "out.bvh")
    clip_in = meshret.load_motion(tmp_path / "src.glb")
    assert out.num_frames == clip_in.num_frames
    # the bundled network moved the arms: the output is not Copy
    copy = meshret.Retargeter.copy().retarget(clip_in,
                                              meshret.load_character(tmp_path / "src.glb"),
                                              meshret.load_character(tmp_path / "tgt.glb"))
    assert (out.rotations - copy.rotations).abs().max() > 1e-3


def test_the_bundled_network_runs_its_output_stage_unless_told_not_to(tmp_path, tiny_data_root):
    """The real CLI: without flags the written clip is the Python default (network + its arm placement),
    with ``--no-place-arms`` the bare network's; the two differ. ``meshret render --ckpt pretrained``
    renders the same default."""
    import subprocess
    import sys

    import meshret
    from meshret.io.gltf import write_gltf_animation
    from meshret.procedural.build import data_root, load_index, load_procedural_character, load_procedural_clips
    from meshret.retarget import Retargeter
    from meshret.rotations import rotation_6d_to_matrix

    folder = next(data_root().glob("procedural-*"))
    names = [c["name"] for c in load_index(folder)["characters"]][:2]
    src, tgt = (load_procedural_character(folder, n) for n in names)
    clip = load_procedural_clips(folder, src.name)["clips"][0]
    motion = meshret.Motion(clip["root"], clip["rotations"], 30.0, list(meshret.CANONICAL_JOINTS), name="clip")
    write_gltf_animation(tmp_path / "src.glb", src, motion.slice(0, 40))
    write_gltf_animation(tmp_path / "tgt.glb", tgt, motion.slice(0, 2))
    base = [sys.executable, "-m", "meshret", "retarget", "--motion", str(tmp_path / "src.glb"),
            "--target", str(tmp_path / "tgt.glb")]
    for flags, name in (([], "default.bvh"), (["--no-place-arms"], "bare.bvh")):
        proc = subprocess.run(base + flags + ["--out", str(tmp_path / name)], capture_output=True, text=True,
                              timeout=600)
        assert proc.returncode == 0, proc.stderr[-2000:]
    assert "no arm placement" in proc.stdout
    clip_in = meshret.load_motion(tmp_path / "src.glb")
    a, b = meshret.load_character(tmp_path / "src.glb"), meshret.load_character(tmp_path / "tgt.glb")
    r = Retargeter.pretrained()
    assert r.task.net.placement_options()["push"] is True
    for name, place in (("default.bvh", None), ("bare.bvh", False)):
        written = rotation_6d_to_matrix(meshret.load_motion(tmp_path / name).rotations)
        api = rotation_6d_to_matrix(r.retarget(clip_in, a, b, place_arms=place).rotations)
        assert (written - api).abs().max() < 1e-3, name
    d = rotation_6d_to_matrix(meshret.load_motion(tmp_path / "default.bvh").rotations)
    e = rotation_6d_to_matrix(meshret.load_motion(tmp_path / "bare.bvh").rotations)
    assert (d - e).abs().max() > 1e-3
    proc = subprocess.run([sys.executable, "-m", "meshret", "render", "--motion", str(tmp_path / "src.glb"),
                           "--target", str(tmp_path / "tgt.glb"), "--ckpt", "pretrained",
                           "--sheet", str(tmp_path / "sheet.png"), "--sheet-frames", "2"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / "sheet.png").stat().st_size > 0


def test_bundled_output_stage_is_the_recipe_files():
    """The stage Retargeter.pretrained() runs (the checkpoint's recipe) is the one recipes/pretrained.yaml
    ships, option for option, and every option is a PlacementOptions field."""
    from dataclasses import fields

    from meshret.config import load_recipe, to_plain
    from meshret.nets.arm_placement import PlacementOptions

    model = torch.load(PRETRAINED_WEIGHTS, weights_only=True)["meshret"]["recipe"]["model"]
    shipped = to_plain(load_recipe("pretrained"))["model"]
    bundled = model["output_placement"]
    assert bundled == shipped["output_placement"]
    assert set(bundled) <= {f.name for f in fields(PlacementOptions)}
    assert model.get("feature_stride", 1) == shipped.get("feature_stride", 1)  # the other inference-only setting


def _bandai_wave_on_mousey(clip: str, target: str):
    """The bundled model, its shipped stage options, a Bandai clip put on Mousey and the target character
    (skips without ../shared/data)."""
    from tests.conftest import shared_path

    import meshret
    from meshret.data.library import put_on_performer
    from meshret.retarget import Retargeter

    path = shared_path("bvh", "bandai", "dataset-1", f"dataset-1_{clip}.bvh")
    chars = shared_path("mixamo", "characters")
    torch.set_num_threads(2)
    src = meshret.load_character(chars / "Mousey.npz")
    tgt = meshret.load_character(chars / f"{target}.npz")
    model = Retargeter.pretrained()
    return model, dict(model.task.net.placement_options()), put_on_performer(meshret.load_motion(path), src), src, tgt


def _joint_acceleration(out, tgt, joint: str) -> torch.Tensor:
    """(T − 2,) the second difference of one joint's position over the clip (cm per frame², frame f at f − 1)."""
    from meshret.kinematics import forward_kinematics
    from meshret.rotations import rotation_6d_to_matrix
    from meshret.skeleton import CANONICAL_PARENTS, JOINT_INDEX

    _, g = forward_kinematics(rotation_6d_to_matrix(out.rotations), out.root, tgt.skeleton.offsets, CANONICAL_PARENTS)
    x = g[:, JOINT_INDEX[joint]]
    return (x[2:] - 2 * x[1:-1] + x[:-2]).norm(dim=-1)


def test_straight_hint_stops_a_waving_elbow_snapping_for_one_frame():
    """Bandai's bye_childish (a fast wave) put on Mousey, onto Goblin_D_Shareyko with the bundled model:
    on frame 56 the turn back towards Copy finds the right arm straight, its elbow hint 0.4 cm off the
    shoulder → wrist axis, and without ``straight_hint`` the solve bent the elbow the other way for that
    frame (12 cm off the placed arm's, back on the next). With the placed arm's elbow filling in the
    largest second difference of the elbow over frames 50–62 drops below two thirds (a hard solve: the
    shipped soft IK keeps that arm off full extension, so there it is below two thirds either way)."""
    model, shipped, motion, src, tgt = _bandai_wave_on_mousey("bye_childish_001", "Goblin_D_Shareyko")
    hard = {**shipped, "soft_reach": None}
    peaks = {name: float(_joint_acceleration(model.retarget(motion, src, tgt, place_arms=opts), tgt,
                                             "RightForeArm")[50:61].max())
             for name, opts in (("off", {**hard, "straight_hint": None}), ("on", {**hard, "straight_hint": 3.0}),
                                ("shipped", shipped))}
    assert peaks["on"] < 0.67 * peaks["off"], peaks
    assert peaks["shipped"] < 0.67 * peaks["off"], peaks


def test_soft_reach_stops_an_elbow_snapping_out_of_a_straight_arm():
    """Bandai's byebye_sad put on Mousey, onto Mutant with the bundled model: the last push-out pass
    straightens the left arm (its wrist goal past the reach) and two frames later brings the goal back
    within it; a hard solve then moves the elbow off the shoulder → wrist axis as the square root of the
    shortfall, a one-frame snap (3.9 cm/frame² on frame 29 against Copy's 0.04). The shipped soft IK
    (``soft_reach``) eases the last share of the reach in: the largest second difference of that elbow
    over frames 24–34 and 140–150 falls below a quarter."""
    model, shipped, motion, src, tgt = _bandai_wave_on_mousey("byebye_sad_001", "Mutant")
    assert shipped.get("soft_reach"), "the bundled stage ships soft IK"
    peaks = {}
    for name, opts in (("hard", {**shipped, "soft_reach": None}), ("soft", shipped)):
        acc = _joint_acceleration(model.retarget(motion, src, tgt, place_arms=opts), tgt, "LeftForeArm")
        peaks[name] = float(torch.cat([acc[23:34], acc[139:150]]).max())
    assert peaks["hard"] > 2.0, peaks  # the snap is there without it
    assert peaks["soft"] < 0.25 * peaks["hard"], peaks
