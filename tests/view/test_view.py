"""``meshret view``: the scene's arrays, the server (HTTP 200, two skinned meshes), and the page in
headless Chromium (scrubbed through the page, both bodies on the screenshot).

The browser test is skipped where Chromium is absent, except in CI (``MESHRET_CI=1``, set by
``.ci/run``), where it fails instead. ``MESHRET_VIEW_SCREENSHOT=PATH`` keeps its screenshot
(the README's ``docs/view.png`` is made so).
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import urllib.request

import numpy as np
import pytest
import torch

try:
    import viser  # noqa: F401
except ImportError:
    if os.environ.get("MESHRET_CI"):
        raise  # the test extra installs viser: in CI a missing viser is a failure
    pytest.skip("the view extra (viser) is not installed", allow_module_level=True)

from meshret.motion import Motion  # noqa: E402

T = 12
from tests.render.test_render import LEFT_ARM, _rot  # noqa: E402  (the render tests' posing helpers)


@pytest.fixture(scope="module")
def pair():
    """Two procedural bodies (average, obese; coarse meshes) and a clip whose left arm swings from
    the T-pose down and across into the belly (contacts, then penetration, at the end)."""
    from meshret.procedural.bodies import make_character

    torch.set_num_threads(1)
    a = make_character("average", resolution=60, name="average")
    b = make_character("obese", resolution=60, name="obese")
    R = torch.eye(3).expand(T, 22, 3, 3).clone()
    for t in range(T):
        f = t / (T - 1)
        R[t, LEFT_ARM] = _rot("y", -150 * f) @ _rot("z", -75 * f)
    motion = Motion(a.skeleton.offsets[0].expand(T, 3).clone(), R, 30.0, name="belly")
    return a, b, motion


@pytest.fixture(scope="module")
def scene(pair):
    from meshret.retarget import Retargeter
    from meshret.view import build_scene

    a, b, motion = pair
    result = Retargeter.copy().retarget(motion, a, b)
    return build_scene(a, motion, b, result, None, labels=("source", "Copy"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_scene_bones_skin_the_mesh_as_meshret_does(scene, pair):
    """The bones sent to three.js (rest: identity at the rest joints; posed: wxyz + position) skin
    the rest mesh onto meshret's own posed vertices (checked with scipy's quaternions, x y z w)."""
    from scipy.spatial.transform import Rotation

    assert [b.key for b in scene.bodies] == ["source", "result"] and scene.num_frames == T
    for body in scene.bodies:
        t = 9
        q = body.bone_wxyz[t]
        Rm = Rotation.from_quat(np.concatenate([q[:, 1:], q[:, :1]], 1)).as_matrix()  # (N, 3, 3)
        local = body.vertices[:, None, :] - body.rest_joints[None]  # (V, N, 3)
        per_bone = np.einsum("nij,vnj->vni", Rm, local) + body.bone_positions[t][None]
        skinned = (body.weights[..., None] * per_bone).sum(1)
        np.testing.assert_allclose(skinned, body.posed[t], atol=2e-4)  # metres: 0.2 mm
    src = scene.source
    # the arm ends inside the belly: no penetration at the T-pose, some at the end, as the curve says
    assert src.ratio[0] == 0 and src.ratio[-1] > 0.05
    np.testing.assert_allclose(scene.curves["penetration source %"], 100 * src.ratio)
    assert scene.curves["source contacts"][-1] > 0 and scene.curves["source contacts"][0] == 0
    # the result stands to the right of the source
    assert scene.bodies[1].vertices[:, 0].min() > src.vertices[:, 0].max()


def test_viewer_serves_two_skinned_meshes(scene):
    from meshret.view.server import Viewer

    with Viewer(scene, port=_free_port()) as v:
        assert v.url.startswith("http://127.0.0.1:")
        with urllib.request.urlopen(v.url, timeout=30) as r:
            assert r.status == 200 and b"<html" in r.read(2000).lower()
        st = v.state()
        assert set(st["skinned_meshes"]) == {"source", "result"}
        assert st["skinned_meshes"]["source"]["vertices"] == scene.bodies[0].vertices.shape[0]
        assert all(m["bones"] == 22 for m in st["skinned_meshes"].values())
        assert st["frames"] == T
        v.set_frame(99)
        assert v.frame == T - 1
        np.testing.assert_allclose(v.meshes["result"].bones[3].wxyz, scene.bodies[1].bone_wxyz[T - 1][3], atol=1e-6)


def _chromium_or_skip():
    from meshret.view.browser import find_chromium

    exe = find_chromium()
    if exe is None:
        if os.environ.get("MESHRET_CI"):
            pytest.fail("MESHRET_CI is set but no Chromium was found: .ci/run installs it (apt-get install chromium)")
        pytest.skip("no Chromium on this machine (apt-get install chromium); CI runs this test")
    return exe


def _halves(img: np.ndarray, panel_x: int):
    """Pixels of the source colour (blue) and the result colour (orange) in the left and the right half
    of the screenshot (the right half left of the control panel). The camera looks at the middle of
    the scene, between the two bodies."""
    img = img[..., :3].astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    blue = (b > r + 20) & (b > g + 5)  # the source's colour, however bright the lighting
    orange = (r > b + 30) & (r >= g)  # the result's
    mid = img.shape[1] // 2
    return ((blue[:, :mid].sum(), orange[:, :mid].sum()), (blue[:, mid:panel_x].sum(), orange[:, mid:panel_x].sum()))


@pytest.mark.slow
def test_browser_shows_both_bodies_and_scrubs(scene, tmp_path):
    """Headless Chromium loads the page, the frame slider is moved through the page (keyboard on its
    thumb), the server follows, and the screenshot shows the source left and the result right."""
    from PIL import Image

    from meshret.view.browser import screenshot_viewer
    from meshret.view.server import Viewer

    _chromium_or_skip()
    out = tmp_path / "view.png"
    with Viewer(scene, port=_free_port()) as v:
        screenshot_viewer(v.url, out, frame=9, viewer=v, width=1280, height=720)
        assert v.frame == 9, "the page's slider did not reach the server"
    img = np.asarray(Image.open(out).convert("RGB"))
    assert img.shape[:2] == (720, 1280) and img.std() > 10, "blank screenshot"
    panel_x = int(img.shape[1] * 0.72)  # viser's control panel floats at the right
    (lb, lo), (rb, ro) = _halves(img, panel_x)
    assert lb > 2000 and lb > 5 * lo, f"left half: {lb} source (blue) px, {lo} result (orange) px"
    assert ro > 2000 and ro > 5 * rb, f"right half: {rb} source (blue) px, {ro} result (orange) px"
    keep = os.environ.get("MESHRET_VIEW_SCREENSHOT")
    if keep:
        shutil.copyfile(out, keep)


def test_cli_view_bad_input_exits_2():
    r = subprocess.run([sys.executable, "-m", "meshret", "view", "--target", "x.npz"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "give RESULT.glb, or --motion" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run([sys.executable, "-m", "meshret", "view", "nothing.bvh"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "nothing.bvh" in r.stderr and "Traceback" not in r.stderr


def test_meshret_view_is_the_api():
    code = ("import sys, meshret; v = meshret.view; import meshret.view as mv; "
            "assert callable(v) and v is mv and 'viser' not in sys.modules; print('ok')")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]


def test_result_glb_scene_beside_its_source(pair, scene, tmp_path):
    """``meshret view RESULT.glb --source-motion CLIP``: the files written by meshret give the same
    scene as the clips in memory (frames, penetration per frame)."""
    from meshret.retarget import Retargeter, write_motion
    from meshret.view import prepare_result

    a, b, motion = pair
    result = Retargeter.copy().retarget(motion, a, b)
    glb = write_motion(tmp_path / "result.glb", result, b)
    src = write_motion(tmp_path / "source.glb", motion, a)  # a GLB carries its performer's mesh
    alone = prepare_result(glb)
    assert [x.key for x in alone.bodies] == ["result"] and alone.num_frames == T
    both = prepare_result(glb, source_motion=src)
    assert [x.key for x in both.bodies] == ["source", "result"] and both.num_frames == T
    np.testing.assert_allclose(both.curves["penetration result %"], scene.curves["penetration result %"], atol=0.5)
    np.testing.assert_allclose(both.curves["penetration source %"], scene.curves["penetration source %"], atol=0.5)
