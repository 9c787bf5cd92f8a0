"""Entry-point plugins (``meshret.plugins``), ``meshret components`` and the example plugin package.

The example plugin is "installed" for a subprocess by a fake distribution: a ``.dist-info`` folder
with ``METADATA`` and ``entry_points.txt`` on ``PYTHONPATH``, next to the package's own folder; no pip,
no network.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import pytest

from tests.conftest import TINY_DATA, TINY_MODEL, TINY_TRAINER

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "meshret-plugin-example"
DIST = "meshret-plugin-example"


# -- helpers -------------------------------------------------------------------------------------------
def _has_key(node, dotted: str) -> bool:
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return False
        node = node[part]
    return True


def tiny_overrides(recipe: str = "quickstart") -> list[str]:
    """conftest's tiny overrides, made valid for ``recipe``: keys it lacks get a ``+``, and PointNet
    ``widths`` lists of the recipe are shortened to the tiny ``model.pointnet_layers``."""
    from meshret.config import load_recipe, to_plain

    cfg = to_plain(load_recipe(recipe))
    out = []
    for item in [*TINY_DATA, *TINY_MODEL, *TINY_TRAINER]:
        key = item.split("=", 1)[0]
        out.append(item if _has_key(cfg, key) else "+" + item)
    layers = next((int(i.split("=", 1)[1]) for i in TINY_MODEL if i.startswith("model.pointnet_layers=")), None)
    if layers:
        for name, node in (cfg.get("model") or {}).items():
            if isinstance(node, dict) and isinstance(node.get("widths"), list) and len(node["widths"]) != layers:
                out.append(f"model.{name}.widths=[{','.join(['16'] * layers)}]")
    return out


def fake_dist(site: Path, dist: str, version: str, entry_points: dict[str, str]) -> None:
    """A minimal installed distribution: ``<site>/<dist>-<version>.dist-info`` with entry points."""
    info = site / f"{dist.replace('-', '_')}-{version}.dist-info"
    info.mkdir(parents=True, exist_ok=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: {version}\n")
    lines = "".join(f"{k} = {v}\n" for k, v in entry_points.items())
    (info / "entry_points.txt").write_text(f"[meshret.plugins]\n{lines}")


@pytest.fixture(scope="module")
def plugin_site(tmp_path_factory) -> Path:
    """A site folder where the example plugin is installed (as a fake distribution)."""
    site = tmp_path_factory.mktemp("site-ok")
    fake_dist(site, DIST, "0.1", {"example": "meshret_plugin_example"})
    return site


@pytest.fixture(scope="module")
def broken_site(tmp_path_factory) -> Path:
    """The example plugin plus ``meshret-broken``, whose module raises on import."""
    site = tmp_path_factory.mktemp("site-broken")
    fake_dist(site, DIST, "0.1", {"example": "meshret_plugin_example"})
    fake_dist(site, "meshret-broken", "0.2", {"broken": "meshret_broken_plugin"})
    (site / "meshret_broken_plugin.py").write_text('raise RuntimeError("boom: this plugin is broken")\n')
    return site


def run_meshret(args, tmp_path, site: Path | None, data_root=None, check=True, extra_env=None, timeout=600):
    env = dict(os.environ, WANDB_MODE="disabled", OMP_NUM_THREADS="1")
    env.pop("MESHRET_NO_PLUGINS", None)
    if data_root is not None:
        env["MESHRET_DATA"] = str(data_root)
    if site is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(site), str(EXAMPLE), *filter(None, [env.get("PYTHONPATH")])])
    env.update(extra_env or {})
    proc = subprocess.run([sys.executable, "-m", "meshret", *args], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=timeout)
    if check and proc.returncode != 0:
        raise AssertionError(f"meshret {' '.join(args)} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n"
                             f"{proc.stderr[-3000:]}")
    return proc


def component_rows(stdout: str) -> dict[tuple[str, str], str]:
    """(kind, name) -> origin from the ``meshret components`` table."""
    rows = {}
    for line in stdout.splitlines():
        if not line.strip() or line.startswith(("KIND", " ", "plugins")):
            continue
        cols = re.split(r"\s{2,}", line.strip())
        if len(cols) == 3:
            rows[(cols[0], cols[1])] = cols[2]
    return rows


# -- through the CLI, with a (fake) installed plugin ------------------------------------------------------
def test_components_lists_the_plugins_layout_and_loss(plugin_site, tmp_path):
    proc = run_meshret(["components"], tmp_path, plugin_site)
    rows = component_rows(proc.stdout)
    assert rows[("sensor layout", "dense_arms")] == DIST
    assert rows[("loss", "hand_speed")] == DIST
    assert rows[("sensor layout", "paper")] == "built-in"
    assert rows[("loss", "rec")] == "built-in"
    from meshret.registry import ALL

    assert {kind for kind, _ in rows} == set(ALL)  # every registry is listed
    assert f"example ({DIST} 0.1): meshret_plugin_example" in proc.stdout
    assert "plugins failed: none" in proc.stdout


def test_recipe_using_the_plugins_components_trains(plugin_site, tiny_data_root, tmp_path):
    args = ["fit", "recipe=quickstart", *tiny_overrides("quickstart"), f"run_dir={tmp_path / 'runs'}",
            "layout.type=dense_arms", "+losses.hand_speed={type: hand_speed, weight: 0.5}"]
    proc = run_meshret(args, tmp_path, plugin_site, tiny_data_root)
    assert "PluginWarning" not in proc.stderr
    (run,) = list((tmp_path / "runs").iterdir())
    recipe = (run / "recipe.yaml").read_text()
    assert "dense_arms" in recipe and "hand_speed" in recipe
    metrics = json.loads((run / "metrics.json").read_text())
    assert "train/hand_speed" in metrics and "train/hand_speed/weighted" in metrics
    assert (run / "checkpoints" / "last.ckpt").exists()


def test_broken_plugin_warns_and_the_rest_keep_working(broken_site, tiny_data_root, tmp_path):
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(1) as pool:  # the fit (independent of the listing) runs beside it
        later_fit = pool.submit(run_meshret, ["fit", "recipe=quickstart", *tiny_overrides("quickstart"),
                                              f"run_dir={tmp_path / 'runs'}"], tmp_path, broken_site, tiny_data_root)
        proc = run_meshret(["components"], tmp_path, broken_site)
        fit = later_fit.result()
    assert "failed to load and is skipped" in proc.stderr
    for word in ("'broken'", "meshret-broken", "meshret_broken_plugin", "RuntimeError", "boom"):
        assert word in proc.stderr, word
    rows = component_rows(proc.stdout)
    assert rows[("sensor layout", "dense_arms")] == DIST  # the good plugin still loaded
    failed = proc.stdout.split("plugins failed:", 1)[1]
    assert "broken (meshret-broken 0.2)" in failed and "RuntimeError: boom" in failed

    assert "failed to load and is skipped" in fit.stderr and "meshret-broken" in fit.stderr
    assert "run folder:" in fit.stdout
    (run,) = list((tmp_path / "runs").iterdir())
    assert (run / "metrics.json").exists()


def test_meshret_no_plugins_disables_autoloading(plugin_site, tiny_data_root, tmp_path):
    proc = run_meshret(["components", "--kind", "layouts", "--kind", "loss"], tmp_path, plugin_site,
                       extra_env={"MESHRET_NO_PLUGINS": "1"})
    rows = component_rows(proc.stdout)
    assert {kind for kind, _ in rows} == {"sensor layout", "loss"}
    assert ("sensor layout", "dense_arms") not in rows and ("loss", "hand_speed") not in rows
    assert ("sensor layout", "paper") in rows
    assert "autoloading is off" in proc.stdout
    # a recipe that needs the plugin now fails cleanly, naming the unknown layout
    fit = run_meshret(["fit", "recipe=quickstart", *tiny_overrides("quickstart"), f"run_dir={tmp_path / 'runs'}",
                       "layout.type=dense_arms"], tmp_path, plugin_site, tiny_data_root, check=False,
                      extra_env={"MESHRET_NO_PLUGINS": "1"})
    assert fit.returncode == 2, fit.stderr[-2000:]
    assert "dense_arms" in fit.stderr and "sensor layout" in fit.stderr


# -- in-process: the loader's bookkeeping (entry points faked by monkeypatching) ------------------------
class FakeDist:
    def __init__(self, name, version="1.0"):
        self.metadata = {"Name": name}
        self.version = version


class FakeEntryPoint:
    def __init__(self, name, value, dist):
        self.name, self.value, self.dist = name, value, FakeDist(dist) if dist else None
        self.attr = value.split(":", 1)[1] if ":" in value else None

    def load(self):
        import importlib

        mod = importlib.import_module(self.value.split(":", 1)[0])
        return getattr(mod, self.attr) if self.attr else mod


@pytest.fixture
def fresh_plugins(monkeypatch, tmp_path):
    """meshret.plugins with empty bookkeeping, a module folder on sys.path, registries restored after."""
    from meshret import plugins, registry

    registry.SENSOR_LAYOUTS.names()  # built-ins (and any real plugins) loaded before we start
    saved = {k: (dict(r._items), dict(r._origin)) for k, r in registry.ALL.items()}
    monkeypatch.setattr(plugins, "LOADED", [])
    monkeypatch.setattr(plugins, "FAILED", [])
    monkeypatch.setattr(plugins, "_AUTOLOADED", [False])
    monkeypatch.setattr(plugins, "_MODULES_DONE", set())
    monkeypatch.delenv("MESHRET_NO_PLUGINS", raising=False)
    monkeypatch.syspath_prepend(str(tmp_path))
    yield plugins, tmp_path
    for k, r in registry.ALL.items():
        r._items, r._origin = saved[k]
    for name in [m for m in sys.modules if m.startswith("mrtest_")]:
        del sys.modules[name]


def _write_module(folder: Path, name: str, body: str) -> None:
    (folder / f"{name}.py").write_text(textwrap.dedent(body))


def test_autoload_attributes_origins_and_records_failures(fresh_plugins, monkeypatch):
    plugins, folder = fresh_plugins
    from meshret.registry import LOSSES

    _write_module(folder, "mrtest_good", """
        from meshret.losses import Loss
        from meshret.registry import LOSSES

        @LOSSES.register("mrtest_zero")
        class Zero(Loss):
            def forward(self, ctx):
                return 0.0
    """)
    _write_module(folder, "mrtest_bad", "raise ValueError('bad plugin')\n")
    eps = [FakeEntryPoint("bad", "mrtest_bad", "mrtest-bad-dist"), FakeEntryPoint("good", "mrtest_good", "mrtest-good")]
    calls = []

    def fake_entry_points(group=None, **kw):
        calls.append(group)
        return eps

    monkeypatch.setattr(plugins.importlib.metadata, "entry_points", fake_entry_points)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        plugins.autoload()
        plugins.autoload()  # once only
    assert calls == ["meshret.plugins"]
    assert LOSSES.origin("mrtest_zero") == "mrtest-good"
    assert [p.name for p in plugins.LOADED] == ["good"] and plugins.LOADED[0].components == [("loss", "mrtest_zero")]
    assert [p.name for p in plugins.FAILED] == ["bad"] and "ValueError: bad plugin" in plugins.FAILED[0].error
    msgs = [str(w.message) for w in caught if issubclass(w.category, plugins.PluginWarning)]
    assert len(msgs) == 1 and "'bad'" in msgs[0] and "mrtest-bad-dist" in msgs[0] and "bad plugin" in msgs[0]


def test_no_plugins_env_and_module_plugins(fresh_plugins, monkeypatch):
    plugins, folder = fresh_plugins
    from meshret.errors import ConfigError
    from meshret.registry import SENSOR_LAYOUTS

    monkeypatch.setenv("MESHRET_NO_PLUGINS", "1")
    monkeypatch.setattr(plugins.importlib.metadata, "entry_points",
                        lambda **kw: pytest.fail("entry points read although MESHRET_NO_PLUGINS=1"))
    plugins.autoload()
    assert plugins.LOADED == [] and plugins.FAILED == []

    # recipe ``plugins: [module]`` (what training.fit calls), attributed to "plugins: <module>"
    _write_module(folder, "mrtest_layouts", """
        from meshret.registry import SENSOR_LAYOUTS
        from meshret.sensors.layouts import GridLayout

        SENSOR_LAYOUTS.register("mrtest_two")(lambda: GridLayout(bones=["Hips"], ls=[0.0], phis=[0.0, 3.0]))
    """)
    from meshret.training import import_plugins

    import_plugins(["mrtest_layouts"])
    import_plugins(["mrtest_layouts"])  # imported once
    assert SENSOR_LAYOUTS.origin("mrtest_two") == "plugins: mrtest_layouts"
    assert SENSOR_LAYOUTS.build("mrtest_two").num_sensors == 2
    assert [p.origin for p in plugins.LOADED] == ["plugins: mrtest_layouts"]
    with pytest.raises(ConfigError, match="mrtest_missing"):
        import_plugins(["mrtest_missing"])


def test_example_plugin_components_work_in_process():
    """The example's layout and loss as objects (imported directly: origin is whoever imports them)."""
    sys.path.insert(0, str(EXAMPLE))
    try:
        import torch

        from meshret.rotations import identity_6d
        from meshret_plugin_example import DenseArmsLayout, HandSpeedLoss
    finally:
        sys.path.remove(str(EXAMPLE))
    layout = DenseArmsLayout()
    coords, parts = layout.coords(), layout.parts()
    assert coords.shape == (12 * 4 * 4 + 6 * 8 * 4, 3) and parts.shape == (coords.shape[0],)
    from meshret.sensors.bones import BONE_INDEX

    on_forearm = coords[coords[:, 0] == BONE_INDEX["LeftForeArm"]]
    assert sorted(set(on_forearm[:, 1].tolist())) == [k / 8 for k in range(8)]
    B, T = 2, 6
    q = identity_6d(B, T, 22) + 0.05 * torch.randn(B, T, 22, 6, generator=torch.Generator().manual_seed(0))
    geo = {"offsets": torch.randn(B, 22, 3, generator=torch.Generator().manual_seed(1)) * 10,
           "height": torch.full((B,), 170.0)}
    loss = HandSpeedLoss(weight=0.5)
    assert loss({"q_src": q, "q_pred": q, "src": geo, "tgt": geo}).item() == 0.0
    q_pred = (q + 0.05 * torch.randn(q.shape, generator=torch.Generator().manual_seed(2))).requires_grad_()
    value = loss({"q_src": q, "q_pred": q_pred, "src": geo, "tgt": geo})
    value.backward()
    assert value.item() > 0 and torch.isfinite(q_pred.grad).all()
