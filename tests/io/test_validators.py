"""meshret's outputs in standard tools: the Khronos glTF validator (npm ``gltf-validator``) passes
every GLB it writes with 0 errors and 0 warnings, and an independent BVH parser (``bvhio``) reads
every BVH it writes with the joint count, frame count and frame time meshret meant.

Targets: a real Mixamo npz character, a glTF character (Ely.glb) and a procedural body. The
validator test is skipped where node or the validator is absent, except in CI (``MESHRET_CI=1``,
set by ``.ci/run``, which installs it), where it fails instead.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
from pathlib import Path

import pytest
import torch

from meshret.motion import Motion
from tests.conftest import shared_path

T = 9
FPS = 30.0

VALIDATE_JS = r"""
const validator = require('gltf-validator');
const fs = require('fs');
const path = process.argv[process.argv.length - 1];
validator.validateBytes(new Uint8Array(fs.readFileSync(path)), {uri: path, maxIssues: 100})
  .then((report) => { console.log(JSON.stringify(report.issues)); })
  .catch((error) => { console.error('validation failed: ' + error); process.exit(1); });
"""


def _rot_z(deg: float) -> torch.Tensor:
    a = math.radians(deg)
    return torch.tensor([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])


def _clip(character) -> Motion:
    """T frames on the character's skeleton: arms lowered step by step, the root bobbing 1 cm."""
    R = torch.eye(3).expand(T, 22, 3, 3).clone()
    for t in range(T):
        R[t, 15] = _rot_z(-8.0 * t)  # LeftArm
        R[t, 19] = _rot_z(8.0 * t)  # RightArm
        R[t, 2] = _rot_z(2.0 * t)  # Spine1
    root = character.skeleton.offsets[0].expand(T, 3).clone()
    root[:, 1] += torch.linspace(0, 1, T)
    return Motion(root, R, FPS, name="lower_arms")


def _target(kind: str):
    import meshret

    if kind == "mixamo":
        return meshret.load_character(shared_path("mixamo", "characters", "AJ.npz"))
    if kind == "gltf":
        return meshret.load_character(shared_path("gltf", "Ely.glb"))
    from meshret.procedural.bodies import make_character

    return make_character("average", resolution=60, name="average")


TARGETS = ["mixamo", "gltf", "procedural"]


@pytest.fixture(scope="module")
def validator() -> tuple[str, dict]:
    """(node, environment) able to require('gltf-validator')."""
    node = shutil.which("node")
    npm = shutil.which("npm")
    env = dict(os.environ)
    if node and npm:
        root = subprocess.run([npm, "root", "-g"], capture_output=True, text=True, timeout=60).stdout.strip()
        env["NODE_PATH"] = os.pathsep.join(p for p in (env.get("NODE_PATH"), root) if p)
        ok = subprocess.run([node, "-e", "require('gltf-validator')"], env=env, capture_output=True, timeout=60)
        if ok.returncode == 0:
            return node, env
    if os.environ.get("MESHRET_CI"):
        pytest.fail("MESHRET_CI is set but the glTF validator is missing: .ci/run installs it "
                    "(npm install -g gltf-validator)")
    pytest.skip("the Khronos glTF validator is not installed (npm install -g gltf-validator); CI runs this test")


@pytest.mark.parametrize("kind", TARGETS)
def test_glb_passes_the_khronos_validator(kind, validator, tmp_path):
    from meshret.retarget import write_motion

    node, env = validator
    character = _target(kind)
    out = write_motion(tmp_path / f"{kind}.glb", _clip(character), character)
    r = subprocess.run([node, "-e", VALIDATE_JS, str(out)], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    issues = json.loads(r.stdout)
    messages = [m for m in issues["messages"] if m["severity"] <= 1]  # 0 error, 1 warning
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, messages[:10]
    assert issues["truncated"] is False


def test_validator_catches_a_broken_glb(validator, tmp_path):
    """The check can fail: a GLB whose JSON names an accessor that does not exist has errors."""
    import pygltflib

    from meshret.retarget import write_motion

    node, env = validator
    character = _target("procedural")
    out = write_motion(tmp_path / "ok.glb", _clip(character), character)
    g = pygltflib.GLTF2().load(str(out))
    g.meshes[0].primitives[0].attributes.POSITION = len(g.accessors) + 5
    bad = tmp_path / "bad.glb"
    g.save_binary(str(bad))
    r = subprocess.run([node, "-e", VALIDATE_JS, str(bad)], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["numErrors"] > 0


@pytest.mark.parametrize("kind", TARGETS)
def test_bvh_reads_in_bvhio(kind, tmp_path):
    if os.environ.get("MESHRET_CI"):
        import bvhio  # the test extra installs it: no skip in CI
    else:
        bvhio = pytest.importorskip("bvhio", reason="bvhio (the test extra) is not installed")
    from meshret.retarget import write_motion

    character = _target(kind)
    out = write_motion(tmp_path / f"{kind}.bvh", _clip(character), character)
    bvh = bvhio.readAsBvh(str(out))
    expected_joints = len(character.rig.names) if character.rig is not None else 22
    assert len(bvh.Root.layout()) == expected_joints
    assert bvh.FrameCount == T
    assert bvh.FrameTime == pytest.approx(1 / FPS, abs=1e-6)
    # and the file says the same in its own words (JOINT/ROOT lines, the Frames line)
    text = Path(out).read_text()
    assert sum(line.split()[0] in ("ROOT", "JOINT") for line in text.splitlines() if line.strip()) == expected_joints
