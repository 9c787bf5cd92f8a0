"""The viewer's server: a :class:`~meshret.view.scene.ViewScene` shown by viser in the browser.

viser (the ``view`` extra) serves its bundled three.js client from this machine (no network) and
keeps the scene on the server: every body is a three.js skinned mesh whose bones (the canonical
joints, rest rotation identity at the rest joint, as :func:`meshret.kinematics.skinning_transforms`)
are set per frame, so the browser skins the mesh itself. three.js blends at most 4 bones per
vertex (viser keeps each vertex's 4 largest weights); meshret's own skinning uses all of them, so
the overlays, posed with meshret's LBS, can sit a hair off the surface where a vertex has more.

Overlays, per frame: arm vertices inside the body (red points), the source's hand sensors in
contact (green), the result's hand sensors whose contact was lost (orange, with a line to the body
sensor of the worst pair), all sensors (toggle). The GUI has the timeline (play/pause, frame
slider, speed), the toggles and the per-frame penetration / contact curves (uPlot).
"""

from __future__ import annotations

import threading
import time

import numpy as np

from .scene import ViewScene

BODY_COLORS = {"source": (70, 115, 235), "result": (240, 140, 60), "copy": (185, 185, 190)}
INSIDE_COLOR = (235, 20, 20)
CONTACT_COLOR = (15, 185, 50)
LOST_COLOR = (255, 140, 0)
SENSOR_COLOR = (40, 90, 255)
CURVE_COLORS = ["#3b6fd8", "#d62728", "#e69500", "#2ca02c", "#ff7f0e", "#9467bd"]
_NOWHERE = np.zeros((1, 3), dtype=np.float32)


class Viewer:
    """A running viewer of one scene (see the module docstring).

    Args:
        scene: what to show.
        host, port: where to listen (``127.0.0.1`` by default: only this machine can connect).
        play: start playing at once.

    Attributes:
        url: ``http://HOST:PORT/``.
        server: the ``viser.ViserServer``.
    """

    def __init__(self, scene: ViewScene, host: str = "127.0.0.1", port: int = 8080, play: bool = False):
        import viser

        self.scene = scene
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.url = f"http://{host}:{self.server.get_port()}/"
        self._frame = 0
        self._playing = play
        self._speed = 1.0
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self.meshes: dict[str, object] = {}
        self._overlays: dict[str, dict[str, object]] = {}
        self._build_scene()
        self._build_gui()
        self.set_frame(0)
        self._thread = threading.Thread(target=self._loop, name="meshret-view-playback", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------------------------------------
    # scene
    def _build_scene(self) -> None:
        sc = self.server.scene
        sc.set_up_direction("+y")
        # the bundled HDRI (viser's own assets) at a low intensity: the bodies keep their colours
        sc.configure_environment_map("warehouse", environment_intensity=0.35)
        lo, hi = self.scene.bounds()
        center = (lo + hi) / 2
        sc.add_grid("/ground", width=float(hi[0] - lo[0]) + 2.0, height=3.0, plane="xz",
                    position=(float(center[0]), float(min(lo[1], 0.0)), float(center[2])), cell_size=0.25,
                    section_size=1.0)
        for b in self.scene.bodies:
            N = b.rest_joints.shape[0]
            identity = np.tile(np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32), (N, 1))
            self.meshes[b.key] = sc.add_mesh_skinned(
                f"/{b.key}/mesh", b.vertices, b.faces, bone_wxyzs=identity, bone_positions=b.rest_joints,
                skin_weights=b.weights, color=BODY_COLORS.get(b.key, (200, 200, 200)), flat_shading=False,
                visible=True)
            top = float(b.posed[:, :, 1].max()) + 0.12
            cx = float((b.vertices[:, 0].min() + b.vertices[:, 0].max()) / 2)
            ov = {"label": sc.add_label(f"/{b.key}/label", b.label, position=(cx, top, 0.0)),
                  "inside": sc.add_point_cloud(f"/{b.key}/inside", _NOWHERE, INSIDE_COLOR, point_size=0.018,
                                               point_shape="circle"),
                  "sensors": sc.add_point_cloud(f"/{b.key}/sensors", _NOWHERE, SENSOR_COLOR, point_size=0.015,
                                                point_shape="circle", visible=False)}
            if b.key == "source" and self.scene.contacts is not None:
                ov["contacts"] = sc.add_point_cloud(f"/{b.key}/contacts", _NOWHERE, CONTACT_COLOR, point_size=0.03,
                                                    point_shape="circle")
            if b.lost is not None:
                ov["lost"] = sc.add_point_cloud(f"/{b.key}/lost", _NOWHERE, LOST_COLOR, point_size=0.03,
                                                point_shape="circle")
                ov["lost_lines"] = sc.add_line_segments(f"/{b.key}/lost_lines", np.zeros((1, 2, 3), np.float32),
                                                        LOST_COLOR, thickness=0.004)
            self._overlays[b.key] = ov
        # camera: in front (+Z), the whole clip in view
        size = hi - lo
        dist = max(float(size[1]), float(size[0]) / 1.6) / (2 * np.tan(np.radians(75) / 2)) * 1.15 + float(hi[2])
        self.server.initial_camera.look_at = (float(center[0]), float(center[1]), float(center[2]))
        self.server.initial_camera.position = (float(center[0]), float(center[1]) + 0.3, float(center[2]) + dist)

    # ------------------------------------------------------------------------------------------------
    # GUI
    def _build_gui(self) -> None:
        gui = self.server.gui
        T = self.scene.num_frames
        gui.add_markdown(f"**{self.scene.title}**")
        with gui.add_folder("Timeline"):
            self.play_button = gui.add_button("Pause" if self._playing else "Play")
            self.frame_slider = gui.add_slider("Frame", min=0, max=max(T - 1, 1), step=1, initial_value=0,
                                               disabled=T < 2)
            self.speed_slider = gui.add_slider("Speed", min=0.1, max=4.0, step=0.1, initial_value=1.0)
            self.readout = gui.add_markdown("")
        with gui.add_folder("Show"):
            self.sensors_box = gui.add_checkbox("Sensors", initial_value=False)
            self.inside_box = gui.add_checkbox("Arm vertices inside (red)", initial_value=True)
            self.contacts_box = gui.add_checkbox("Contacts (green) / lost (orange)", initial_value=True)
            self.copy_box = gui.add_checkbox("Copy beside the result", initial_value=True,
                                             disabled=self.scene.body("copy") is None)
        self._build_curves()

        @self.play_button.on_click
        def _(_):
            self.set_playing(not self._playing)

        @self.frame_slider.on_update
        def _(_):
            if int(self.frame_slider.value) != self._frame:
                self.set_frame(int(self.frame_slider.value))

        @self.speed_slider.on_update
        def _(_):
            self._speed = float(self.speed_slider.value)

        for box in (self.sensors_box, self.inside_box, self.contacts_box, self.copy_box):
            box.on_update(lambda _: self._apply(self._frame))

    def _build_curves(self) -> None:
        import viser.uplot as up

        T = self.scene.num_frames
        x = np.arange(T, dtype=np.float64)
        groups = (("Penetration per frame (% of arm vertices inside)", "penetration"),
                  ("Contacts per frame (source hand sensors in contact / lost)", "contact"))
        self.curves = {}
        with self.server.gui.add_folder("Curves"):
            for title, what in groups:
                names = [n for n in self.scene.curves if (n.startswith("penetration") if what == "penetration"
                                                          else not n.startswith("penetration"))]
                if not names:
                    continue
                series = [up.Series(label="frame")] + [
                    up.Series(label=n, stroke=CURVE_COLORS[i % len(CURVE_COLORS)], width=1.5)
                    for i, n in enumerate(names)]
                data = (x,) + tuple(np.asarray(self.scene.curves[n], dtype=np.float64) for n in names)
                self.curves[what] = self.server.gui.add_uplot(data, tuple(series), title=title, aspect=1.6,
                                                              scales={"x": up.Scale(time=False)})

    # ------------------------------------------------------------------------------------------------
    # frames
    @property
    def frame(self) -> int:
        return self._frame

    @property
    def playing(self) -> bool:
        return self._playing

    def set_playing(self, playing: bool) -> None:
        self._playing = bool(playing)
        self.play_button.label = "Pause" if self._playing else "Play"

    def set_frame(self, i: int) -> None:
        """Show frame ``i`` (clamped to the clip)."""
        i = int(np.clip(i, 0, self.scene.num_frames - 1))
        with self._lock:
            self._frame = i
            if int(self.frame_slider.value) != i:
                self.frame_slider.value = i
            self._apply(i)

    def _apply(self, i: int) -> None:
        with self._lock, self.server.atomic():
            for b in self.scene.bodies:
                mesh, ov = self.meshes[b.key], self._overlays[b.key]
                shown = b.key != "copy" or bool(self.copy_box.value)
                mesh.visible = shown
                ov["label"].visible = shown
                for bone, q, p in zip(mesh.bones, b.bone_wxyz[i], b.bone_positions[i]):
                    bone.wxyz = q
                    bone.position = p
                _points(ov["inside"], b.posed[i][b.inside[i]], INSIDE_COLOR, shown and self.inside_box.value)
                _points(ov["sensors"], b.sensors[i][b.valid], SENSOR_COLOR, shown and self.sensors_box.value)
                if "contacts" in ov:
                    _points(ov["contacts"], b.sensors[i][self.scene.contacts[i]], CONTACT_COLOR,
                            self.contacts_box.value)
                if "lost" in ov:
                    lost = b.lost[i]
                    _points(ov["lost"], b.sensors[i][lost], LOST_COLOR, shown and self.contacts_box.value)
                    seg = np.stack([b.sensors[i][lost], b.sensors[i][b.partner[i][lost]]], 1)
                    line = ov["lost_lines"]
                    if len(seg) and shown and self.contacts_box.value:
                        line.points = seg.astype(np.float32)
                        line.visible = True
                    else:
                        line.visible = False
            self.readout.content = self._readout(i)

    def _readout(self, i: int) -> str:
        sc = self.scene
        parts = [f"frame **{i}** / {sc.num_frames - 1} · {i / sc.fps:.2f} s"]
        for b in sc.bodies:
            parts.append(f"{b.key}: {100 * b.ratio[i]:.1f} % inside"
                         + (f", {int(b.lost[i].sum())} lost" if b.lost is not None else ""))
        if sc.contacts is not None:
            parts.append(f"source contacts: {int(sc.contacts[i].sum())}")
        return "  \n".join(parts)

    def _loop(self) -> None:
        while not self._stop.is_set():
            start = time.monotonic()
            if self._playing and self.scene.num_frames > 1:
                self.set_frame((self._frame + 1) % self.scene.num_frames)
            wait = 1.0 / (self.scene.fps * max(self._speed, 1e-3)) - (time.monotonic() - start)
            self._stop.wait(max(wait, 0.005))

    # ------------------------------------------------------------------------------------------------
    def state(self) -> dict:
        """The server-side scene: skinned meshes (name -> vertex and bone counts), frames, frame, playing."""
        meshes = {}
        for key, m in self.meshes.items():
            meshes[key] = {"vertices": int(np.asarray(m.vertices).shape[0]), "bones": len(m.bones),
                           "visible": bool(m.visible)}
        return {"skinned_meshes": meshes, "frames": self.scene.num_frames, "frame": self._frame,
                "playing": self._playing, "clients": len(self.server.get_clients()), "url": self.url}

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.server.stop()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


def _points(handle, pts: np.ndarray, color, visible) -> None:
    """Move a point cloud (one colour, set once: per-point colours would have to change length in step
    with the points, and a client that gets one before the other draws nothing)."""
    if len(pts) and visible:
        handle.points = pts.astype(np.float32)
        handle.visible = True
    else:
        handle.visible = False
