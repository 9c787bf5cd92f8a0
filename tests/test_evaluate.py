"""``meshret evaluate``: aggregation, per-pair metrics, the printed table against the JSON, the CLI on tiny data."""

import json
import re

import numpy as np
import pytest
import torch

from meshret.data.splits import SPLITS
from meshret.evaluate import columns, format_table, pair_rows, pool_tables, to_markdown, write_outputs
from meshret.metrics.inputs import build_metrics
from tests.conftest import TINY_DATA, TINY_MODEL, TINY_TRAINER
from tests.test_fit_cli import run_cli

METRICS = [k for k, _, _ in columns()]


def plus(overrides):
    """``+key=value``: sets a key whether or not the recipe already has it (the tiny lists run on any recipe)."""
    return [o if o.startswith("+") else "+" + o for o in overrides]


def held(metric, value, n):
    """``metric`` with its states as if fed items averaging ``value`` (as shown, ``scale``d) over ``n``;
    left unfed when ``value`` is None."""
    if value is None:
        return metric
    sums = [k for k in metric._defaults if k not in (metric.count_state, "inputs_seen")]
    assert len(sums) == 1, sums
    setattr(metric, sums[0], torch.tensor(value / metric.scale * n, dtype=torch.float64))
    setattr(metric, metric.count_state, torch.tensor(n))
    metric.inputs_seen = torch.tensor(1)
    return metric


def record(split, **rows):
    """``(split, {row: {key: metric}})`` as :func:`pool_tables` takes them; unnamed metrics unfed."""
    return split, {r: {k: held(m, *metrics.get(k, (None, 0))) for k, m in build_metrics(None).items()}
                   for r, metrics in rows.items()}


# -- aggregation ---------------------------------------------------------------------------------------
def test_pool_tables_pool_within_a_split_and_average_splits():
    pairs = [
        record("UC+UM", Source={"contact_error": (0.0, 10), "jitter": (1.0, 100)},
               Copy={"mse": (2.0, 30), "contact_error": (1.0, 10), "penetration": (4.0, 5), "jitter": (3.0, 100)}),
        record("UC+UM", Source={"contact_error": (0.0, 30), "jitter": (2.0, 300)},
               Copy={"mse": (None, 0), "contact_error": (3.0, 30), "penetration": (8.0, 15), "jitter": (5.0, 300)}),
        record("SC+SM", Source={"contact_error": (0.0, 0), "jitter": (4.0, 10)},
               Copy={"mse": (1.0, 10), "contact_error": (0.0, 0), "penetration": (2.0, 5), "jitter": (6.0, 10)}),
    ]
    out = pool_tables(pairs, ["Source", "Copy"], METRICS)
    assert set(out["splits"]) == set(SPLITS)
    uc = out["splits"]["UC+UM"]
    assert uc["Copy"]["mse"] == pytest.approx(2.0)  # the pair without ground truth is skipped
    assert uc["Copy"]["contact_error"] == pytest.approx((1.0 * 10 + 3.0 * 30) / 40)  # pooled over contact pairs
    assert uc["Copy"]["penetration"] == pytest.approx((4.0 * 5 + 8.0 * 15) / 20)  # pooled over frames
    assert uc["Source"]["jitter"] == pytest.approx((1.0 * 100 + 2.0 * 300) / 400)
    assert uc["Source"]["mse"] is None and uc["Source"]["mse_lc"] is None
    sm = out["splits"]["SC+SM"]
    assert sm["Copy"]["contact_error"] == 0.0  # no source contact: 0, the metric's convention
    for s in ("SC+UM", "UC+SM"):  # no pairs: nothing to report
        assert all(v is None for row in out["splits"][s].values() for v in row.values())
    avg = out["average"]
    assert avg["Copy"]["mse"] == pytest.approx((2.0 + 1.0) / 2)  # unweighted over the splits that have a value
    assert avg["Copy"]["penetration"] == pytest.approx((uc["Copy"]["penetration"] + 2.0) / 2)
    assert avg["Source"]["mse"] is None


def _parse_table(text):
    """{block: {row: [values]}} from format_table's text ('-' -> None)."""
    blocks, current = {}, None
    for line in text.splitlines():
        m = re.match(r"== (\S+)", line)
        if m:
            current = blocks.setdefault(m.group(1), {})
            continue
        if current is None or not line.strip() or line.startswith("Method"):
            continue
        tokens = line.split()
        vals = tokens[-len(METRICS):]
        current[" ".join(tokens[:-len(METRICS)])] = [None if v == "-" else float(v) for v in vals]
    return blocks


def _check_table_matches(result, text, digits=4):
    blocks = _parse_table(text)
    assert set(blocks) == set(SPLITS) | {"Average"}
    for name, rows in blocks.items():
        table = result["average"] if name == "Average" else result["splits"][name]
        assert list(rows) == result["meta"]["rows"]
        for row, vals in rows.items():
            for m, v in zip(METRICS, vals):
                ref = table[row][m]
                assert (v is None) == (ref is None), (name, row, m)
                if ref is not None:
                    assert v == pytest.approx(round(ref, digits), abs=10 ** -digits), (name, row, m)


def test_table_markdown_and_json_hold_the_same_numbers(tmp_path):
    pairs = [record(s, Source={"contact_error": (0.0, 5), "penetration": (1.5, 4), "jitter": (0.25, 9)},
                    Copy={"mse": (0.123456, 7), "mse_lc": (0.01, 7), "contact_error": (1.7, 5),
                          "penetration": (5.26, 4), "jitter": (0.3, 9)}) for s in SPLITS[:3]]
    result = {**pool_tables(pairs, ["Source", "Copy"], METRICS), "meta": {"rows": ["Source", "Copy"]}}
    text = format_table(result)
    _check_table_matches(result, text)
    assert "== SC+SM" in text  # a split without pairs is still shown
    md = to_markdown(result)
    assert "| Copy | 0.1235 | 0.0100 | 1.7000 | 5.2600 | 0.3000 | - | - | - |" in md  # posture columns unfed
    assert md.count("| Source |") == (len(SPLITS) + 1) + len(METRICS)
    paths = write_outputs(result, tmp_path / "out")
    assert json.loads(paths["json"].read_text()) == result
    assert paths["markdown"].read_text() == md
    assert not list((tmp_path / "out").glob("*.tmp*"))


# -- metrics of one pair ---------------------------------------------------------------------------------
def test_copy_on_the_same_body_is_exact_and_source_has_no_contact_error(tiny_library):
    import torch

    from meshret.evaluate import EVAL_FPS, MetricGeometry
    from meshret.motion import Motion
    from meshret.retarget import Retargeter

    torch.set_num_threads(1)
    clip = next(c for c in tiny_library.clips if c.motion == "hand_on_chest_00")  # a hand-body contact
    body = tiny_library.characters[clip.character]
    motion = Motion(clip.root, clip.rotations, clip.fps).resample(EVAL_FPS)
    copy = Retargeter.copy().retarget(motion, body, body)
    rows = pair_rows(motion, body, body, {"Copy": copy}, gt=motion, geometry=MetricGeometry("paper"),
                     penetration_stride=20)
    assert rows["Copy"]["mse"]["value"] == pytest.approx(0.0, abs=1e-8)
    assert rows["Copy"]["mse_lc"]["value"] == pytest.approx(0.0, abs=1e-8)
    assert rows["Source"]["mse"]["value"] is None
    assert rows["Source"]["contact_error"]["n"] > 0  # the clip has hand-body contacts ...
    assert rows["Source"]["contact_error"]["value"] == 0.0  # ... and the source keeps them all
    assert rows["Copy"]["contact_error"]["value"] == pytest.approx(0.0, abs=1e-6)
    assert rows["Copy"]["penetration"]["value"] == pytest.approx(rows["Source"]["penetration"]["value"])
    assert rows["Copy"]["jitter"]["value"] == pytest.approx(rows["Source"]["jitter"]["value"], rel=1e-4)


# -- the command line ----------------------------------------------------------------------------------------
def test_cli_errors_name_the_problem(tiny_data_root, tmp_path, capsys):
    from meshret.cli.main import main

    assert main(["evaluate", "--ckpt", "none"]) == 2
    assert "recipe=NAME" in capsys.readouterr().err
    assert main(["evaluate", "--ckpt", str(tmp_path / "missing.ckpt")]) == 2
    assert "missing.ckpt" in capsys.readouterr().err
    assert main(["evaluate", "--ckpt", "none", "recipe=meshret", "data.val_per_splt=3"]) == 2
    err = capsys.readouterr().err
    assert "val_per_splt" in err and "val_per_split" in err


@pytest.mark.slow
def test_cli_evaluates_a_tiny_checkpoint_and_copy_refinement(tiny_data_root, tmp_path):
    runs = tmp_path / "runs"
    run_cli(["fit", "recipe=meshret", *plus(TINY_DATA + TINY_MODEL + TINY_TRAINER), f"run_dir={runs}",
             "run_name=tiny"], tiny_data_root, tmp_path)
    ckpt = runs / "tiny" / "checkpoints" / "last.ckpt"
    out = tmp_path / "eval"
    proc = run_cli(["evaluate", "--ckpt", str(ckpt), "--ckpt", "none", "--refine", "2", "--max-items", "1",
                    "--penetration-stride", "30", "--out", str(out)], tiny_data_root, tmp_path)
    result = json.loads((out / "evaluation.json").read_text())
    assert result["meta"]["rows"] == ["Source", "Copy", "Copy+refine2", "MeshRet", "MeshRet+refine2"]
    assert result["meta"]["checkpoints"] == {"MeshRet": str(ckpt)}
    assert result["meta"]["recipe"] == "meshret"  # taken from the checkpoint
    text = proc.stdout[proc.stdout.index("== "):proc.stdout.index("wrote ")]
    _check_table_matches(result, text)
    # the source diagnosis of every evaluated source clip (generated clips: clean)
    assert "source diagnosis:" in proc.stdout
    assert result["sources"] and all(0.0 <= d["mean_ratio"] <= d["max_ratio"] <= 1.0 for d in result["sources"])
    assert result["meta"]["penetrating_sources"] == sum(d["penetrating"] for d in result["sources"])
    assert (out / "evaluation.md").read_text() == to_markdown(result)
    assert all(result["meta"]["counts"][s]["pairs"] == 1 for s in SPLITS)
    for s in SPLITS:
        table = result["splits"][s]
        assert table["Source"]["contact_error"] == 0.0
        assert table["Source"]["mse"] is None
        assert table["Copy"]["mse"] is not None  # procedural data: every pair has ground truth
        assert all(table[r]["penetration"] is not None for r in result["meta"]["rows"])


def _hand_cosines(src_joints: np.ndarray, out_joints: np.ndarray) -> np.ndarray:
    """(T,) by hand: the mean cosine of left hand -> head, right hand -> head, left -> right hand."""
    from meshret.skeleton import JOINT_INDEX

    lh, rh, head = JOINT_INDEX["LeftHand"], JOINT_INDEX["RightHand"], JOINT_INDEX["Head"]

    def vectors(j):
        return [j[:, head] - j[:, lh], j[:, head] - j[:, rh], j[:, rh] - j[:, lh]]

    cos = [(a * b).sum(-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
           for a, b in zip(vectors(src_joints), vectors(out_joints))]
    return np.mean(cos, axis=0)


def _torso_degrees(out_global: np.ndarray, copy_global: np.ndarray) -> np.ndarray:
    """(T,) by hand (scipy): the largest angle over hips and spine joints between two global rotations."""
    from scipy.spatial.transform import Rotation

    from meshret.skeleton import JOINT_INDEX

    idx = [JOINT_INDEX[n] for n in ("Hips", "Spine", "Spine1", "Spine2")]
    rel = np.einsum("tjba,tjbc->tjac", out_global[:, idx], copy_global[:, idx])  # R_outᵀ R_copy
    return np.degrees(Rotation.from_matrix(rel.reshape(-1, 3, 3)).magnitude()).reshape(len(rel), -1).max(-1)


@pytest.mark.slow
def test_cli_reports_hand_cosine_and_torso_deviation_per_pair_and_pooled(tiny_data_root, tiny_library, tmp_path):
    """Issue 15's posture columns through ``meshret evaluate`` (Copy and Copy+refine2, one pair a split),
    against the hand-direction cosine and the torso angles computed here from the same clips."""
    from meshret.evaluate import EVAL_FPS
    from meshret.kinematics import forward_kinematics
    from meshret.motion import Motion
    from meshret.retarget import Retargeter
    from meshret.rotations import rotation_6d_to_matrix

    out = tmp_path / "eval"
    proc = run_cli(["evaluate", "--ckpt", "none", "--refine", "2", "--max-items", "1", "--penetration-stride", "30",
                    "--out", str(out), "recipe=meshret", *plus(TINY_DATA)], tiny_data_root, tmp_path)
    result = json.loads((out / "evaluation.json").read_text())
    keys = [c["key"] for c in result["meta"]["columns"]]
    assert keys[-3:] == ["hand_cosine", "torso_deviation", "torso_deviation_max"]
    header = next(ln for ln in proc.stdout.splitlines() if ln.startswith("Method"))
    assert header.endswith("Hand cos   Torso dev  Torso dev max"), header

    def fk(motion, character):
        g, j = forward_kinematics(rotation_6d_to_matrix(motion.rotations), motion.root, character.skeleton.offsets,
                                  character.skeleton.parents)
        return g.double().numpy(), j.double().numpy()

    moved = []
    for pair in result["pairs"]:
        clip = tiny_library.find(pair["source"], pair["motion"])
        source, target = tiny_library.characters[pair["source"]], tiny_library.characters[pair["target"]]
        motion = Motion(clip.root, clip.rotations, float(clip.fps), name=f"{clip.character}/{clip.motion}",
                        source=clip.source).resample(EVAL_FPS)
        g_src, j_src = fk(motion, source)
        for row, steps in (("Copy", 0), ("Copy+refine2", 2)):
            g_out, j_out = fk(Retargeter.copy().retarget(motion, source, target, refine=steps), target)
            got = pair["rows"][row]
            cos, dev = _hand_cosines(j_src, j_out), _torso_degrees(g_out, g_src)  # Copy's globals = the source's
            assert got["hand_cosine"]["value"] == pytest.approx(cos.mean(), abs=2e-5), (pair, row)
            assert got["torso_deviation"]["value"] == pytest.approx(dev.mean(), abs=2e-3), (pair, row)
            assert got["torso_deviation_max"]["value"] == pytest.approx(dev.max(), abs=2e-3), (pair, row)
            assert got["hand_cosine"]["n"] == got["torso_deviation"]["n"] == motion.num_frames
            if row == "Copy":
                assert got["torso_deviation_max"]["value"] == 0.0  # Copy is the reference of the torso
                copy_cos = got["hand_cosine"]["value"]
            else:  # refinement keeps the hips and spine (0°) and moves the arms: the hand column changes
                assert got["torso_deviation_max"]["value"] < 1e-2
                moved.append(abs(got["hand_cosine"]["value"] - copy_cos))
        src_row = pair["rows"]["Source"]
        assert src_row["hand_cosine"]["value"] == pytest.approx(1.0, abs=1e-6)
        assert src_row["torso_deviation_max"]["value"] == 0.0
    assert max(moved) > 1e-4  # the hand-direction column is not a constant
    # pooled: one pair a split, so each split holds its pair's values; the average is their mean
    for key in ("hand_cosine", "torso_deviation", "torso_deviation_max"):
        for row in ("Copy", "Copy+refine2"):
            by_split = {p["split"]: p["rows"][row][key]["value"] for p in result["pairs"]}
            for s in SPLITS:
                assert result["splits"][s][row][key] == pytest.approx(by_split[s], rel=1e-6)
            assert result["average"][row][key] == pytest.approx(np.mean(list(by_split.values())), rel=1e-6)
    _check_table_matches(result, proc.stdout[proc.stdout.index("== "):proc.stdout.index("wrote ")])
