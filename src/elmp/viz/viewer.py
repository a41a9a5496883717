"""The interactive viewer (``elmp view TRAJ… [--problems FILE]``): a viser server in the browser.

It shows what the static page of :mod:`elmp.viz.html` shows (robot link meshes moved along the
trajectory by elmp's FK, the scene and tool primitives, the target ghost and axes, optionally the
collision spheres), with a problem selector, a waypoint slider and a play / pause button. The
server binds to 127.0.0.1 unless told otherwise. viser (``pip install viser``) is imported only
when a viewer starts, so the rest of elmp works without it.

:func:`start_viewer` returns a running :class:`Viewer` (tests, notebooks); :func:`view` blocks
until Ctrl-C; :func:`main_view` is the body of the ``view`` verb.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from elmp.errors import InputError
from elmp.geometry.transforms import matrix_to_quat_np
from elmp.types import RESULT_KEYS
from elmp.viz.html import CAMERA, COLOURS, export_html
from elmp.viz.scene_data import RobotVisual, Shape, ViewData, build_views, load_trajectories

GHOST_OPACITY = 0.35
SPHERE_OPACITY = 0.45


def _import_viser():
    try:
        import viser
    except ImportError as e:
        raise InputError(
            "the live viewer needs the viser package: pip install viser (or write a static page with --html OUT)",
            "viser",
        ) from e
    return viser


def _rgb(name: str) -> tuple[int, int, int]:
    return tuple(int(round(255 * c)) for c in COLOURS[name])


def _pose(T: np.ndarray) -> dict:
    return {"wxyz": matrix_to_quat_np(np.asarray(T)[:3, :3]), "position": np.asarray(T)[:3, 3].copy()}


class Viewer:
    """A running viser server showing ``views``; drive it with :meth:`set_view`, :meth:`set_frame`,
    :meth:`play`, end it with :meth:`stop`. ``link_handles[k]`` is the scene node of the k-th
    shown frame of ``visual`` (its pose is the current waypoint's FK)."""

    def __init__(self, server, visual: RobotVisual, views: list[ViewData], spheres: bool = False):
        self.server = server
        self.visual = visual
        self.views = views
        self.view_index = 0
        self.frame = 0
        self.playing = False
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._view_nodes: list = []
        self._sphere_nodes: list = []
        self._labels = [f"{i + 1}: {v.label}" for i, v in enumerate(views)]
        scene = server.scene
        scene.add_grid("/grid", width=3.0, height=3.0, cell_size=0.1, section_size=0.5, position=(0.4, 0.0, 0.0))
        self.link_handles = []
        for name, mesh in zip(visual.frame_names, visual.meshes):
            h = scene.add_frame(f"/robot/{name}", show_axes=False)
            self.link_handles.append(h)
            if mesh is not None:
                scene.add_mesh_simple(
                    f"/robot/{name}/mesh", mesh.vertices, mesh.faces, color=_rgb("robot"), flat_shading=True
                )
        for i, (k, s) in enumerate(zip(visual.sphere_frame, visual.spheres)):
            self._sphere_nodes.append(
                scene.add_icosphere(
                    f"/robot/{visual.frame_names[k]}/sphere_{i}",
                    radius=float(s[3]),
                    color=_rgb("spheres"),
                    opacity=SPHERE_OPACITY,
                    subdivisions=2,
                    position=tuple(s[:3]),
                    visible=False,
                )
            )
        self._robot_spheres = list(self._sphere_nodes)

        gui = server.gui
        gui.add_markdown("**elmp viewer**")
        self.info = gui.add_markdown("")
        self.dropdown = None
        if len(views) > 1:
            self.dropdown = gui.add_dropdown("problem", self._labels, initial_value=self._labels[0])
            self.dropdown.on_update(lambda _e: self.set_view(self._labels.index(self.dropdown.value)))
        self.slider = gui.add_slider("waypoint", min=0, max=max(views[0].n_frames - 1, 1), step=1, initial_value=0)
        self.slider.on_update(lambda _e: self.set_frame(int(self.slider.value)))
        self.play_button = gui.add_button("play")
        self.play_button.on_click(lambda _e: self.play(not self.playing))
        self.speed = gui.add_slider("speed", min=0.25, max=4.0, step=0.25, initial_value=1.0)
        self.spheres_box = None
        if spheres:
            self.spheres_box = gui.add_checkbox("collision spheres", initial_value=False)
            self.spheres_box.on_update(lambda _e: self._show_spheres(self.spheres_box.value))
        self.set_view(0)
        self._thread = threading.Thread(target=self._loop, name="elmp-viewer-play", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ state
    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        return f"http://{self.server.get_host()}:{self.port}"

    def set_view(self, i: int) -> None:
        with self._lock:
            self.view_index = int(np.clip(i, 0, len(self.views) - 1))
            v = self.views[self.view_index]
            for h in self._view_nodes:
                h.remove()
            self._view_nodes = []
            self._sphere_nodes = list(self._robot_spheres)
            self._add_view_nodes(v)
            self.slider.max = max(v.n_frames - 1, 1)
            self.slider.disabled = v.n_frames < 2
            if self.dropdown is not None and self.dropdown.value != self._labels[self.view_index]:
                self.dropdown.value = self._labels[self.view_index]
            parts = [v.label, v.env, f"tool {v.tool_name}" if v.tool_name else "no tool"]
            parts += [f"planner {v.planner}" if v.planner else "", f"{v.n_frames} waypoints over {v.clock[-1]:.2f} s"]
            self.info.content = " · ".join(p for p in parts if p)
            c, r = v.centre, v.radius
            az, el = CAMERA["azimuth"], CAMERA["elevation"]
            d = 0.9 * r / np.sin(0.35) * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
            self.server.initial_camera.position = tuple(c + d)
            self.server.initial_camera.look_at = tuple(c)
            for client in self.server.get_clients().values():
                client.camera.position, client.camera.look_at = tuple(c + d), tuple(c)
            self.frame = -1
            self.set_frame(0)

    def set_frame(self, t: int) -> None:
        with self._lock:
            v = self.views[self.view_index]
            t = int(np.clip(t, 0, v.n_frames - 1))
            if t != self.frame:
                self.frame = t
                with self.server.atomic():
                    for h, T in zip(self.link_handles, v.frames[t]):
                        p = _pose(T)
                        h.wxyz, h.position = p["wxyz"], p["position"]
            if int(self.slider.value) != t:
                self.slider.value = t

    def play(self, playing: bool = True) -> None:
        self.playing = bool(playing) and self.views[self.view_index].n_frames > 1
        self.play_button.label = "pause" if self.playing else "play"

    def _show_spheres(self, on: bool) -> None:
        with self._lock:
            for h in self._sphere_nodes:
                h.visible = bool(on)

    def _add_view_nodes(self, v: ViewData) -> None:
        scene = self.server.scene
        tcp = f"/robot/{self.visual.frame_names[self.visual.tcp_slot]}"
        nodes = self._view_nodes
        for i, s in enumerate(v.obstacles):
            nodes.append(self._add_shape(f"/scene/{i}_{s.type}", s, _rgb("scene")))
        if v.cloud is not None:
            colours = np.tile(np.asarray(_rgb("scene"), dtype=np.uint8), (len(v.cloud), 1))
            nodes.append(scene.add_point_cloud("/scene/cloud", points=v.cloud.astype(np.float32), colors=colours,
                                               point_size=0.006))  # fmt: skip
        for i, s in enumerate(v.tool):
            nodes.append(self._add_shape(f"{tcp}/tool_{i}", s, _rgb("tool")))
        show = self.spheres_box is not None and bool(self.spheres_box.value)
        for i, s in enumerate(v.tool_spheres):
            h = scene.add_icosphere(
                f"{tcp}/tool_sphere_{i}",
                radius=float(s[3]),
                color=_rgb("spheres"),
                opacity=SPHERE_OPACITY,
                subdivisions=2,
                position=tuple(s[:3]),
                visible=show,
            )
            nodes.append(h)
            self._sphere_nodes.append(h)
        if v.target is not None:  # the ghost's nodes are children of /target: removed with it
            nodes.append(scene.add_frame("/target", axes_length=0.1, axes_radius=0.004, **_pose(v.target)))
            for k, T_tcp_link in self.visual.ghost:
                mesh = self.visual.meshes[k]
                scene.add_mesh_simple(
                    f"/target/ghost_{self.visual.frame_names[k]}",
                    mesh.vertices,
                    mesh.faces,
                    color=_rgb("target"),
                    opacity=GHOST_OPACITY,
                    flat_shading=True,
                    **_pose(T_tcp_link),
                )
            for i, s in enumerate(v.tool):
                self._add_shape(f"/target/ghost_tool_{i}", s, _rgb("target"), GHOST_OPACITY)

    def _add_shape(self, name: str, s: Shape, colour, opacity: float | None = None):
        scene = self.server.scene
        pose = _pose(s.matrix)
        if s.type == "box":
            return scene.add_box(name, color=colour, dimensions=tuple(2 * np.asarray(s.scale)), opacity=opacity, **pose)
        if s.type == "cylinder":
            return scene.add_cylinder(
                name, radius=s.scale[0], height=2 * s.scale[2], color=colour, opacity=opacity, **pose
            )
        return scene.add_icosphere(name, radius=s.scale[0], color=colour, opacity=opacity, subdivisions=3, **pose)

    def _loop(self) -> None:
        while not self._stop.is_set():
            v = self.views[self.view_index]
            if self.playing and v.n_frames > 1:
                f = (self.frame + 1) % v.n_frames
                self.set_frame(f)
                clock = v.clock  # the trajectory's time_from_start: wait until the next waypoint's time
                wait = clock[f + 1] - clock[f] if f + 1 < v.n_frames else 0.8
                self._stop.wait(max(float(wait), 1e-3) / max(float(self.speed.value), 1e-3))
            else:
                self._stop.wait(0.05)

    def stop(self) -> None:
        """Stop playback and the server (its port is free afterwards)."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.server.stop()


def _check_port(port) -> None:
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise InputError(f"expected a TCP port 0-65535 (0: any free one), got {port!r}", "port")


def start_viewer(
    problems,
    trajectories=None,
    host: str = "127.0.0.1",
    port: int = 8080,
    spheres: bool = False,
    robot=None,
    play: bool = True,
    verbose: bool = False,
) -> Viewer:
    """Start a viser server showing ``trajectories`` in their ``problems`` (same arguments as
    :func:`elmp.viz.html.export_html`); returns at once. ``port=0`` picks a free port; a busy
    port is replaced by the next free one (``Viewer.port`` says which). A port outside
    0-65535 is an InputError (field ``port``)."""
    _check_port(port)
    viser = _import_viser()
    visual, views = build_views(problems, trajectories, spheres=spheres, robot=robot)
    server = viser.ViserServer(host=host, port=port, verbose=verbose)
    try:
        viewer = Viewer(server, visual, views, spheres=spheres)
    except BaseException:
        server.stop()
        raise
    viewer.play(play)
    return viewer


def view(problems, trajectories=None, host: str = "127.0.0.1", port: int = 8080, spheres: bool = False, robot=None):
    """Serve the viewer until Ctrl-C (see :func:`start_viewer`)."""
    viewer = start_viewer(problems, trajectories, host=host, port=port, spheres=spheres, robot=robot)
    print(f"elmp view: {len(viewer.views)} trajectories at {viewer.url} (Ctrl-C to stop)", flush=True)
    threads = [t for t in threading.enumerate() if t is not threading.current_thread() and not t.daemon]
    try:
        while True:
            time.sleep(0.5)
            if threads and not any(t.is_alive() for t in threads):  # the server's threads died
                raise RuntimeError("the viewer's server stopped")
    except KeyboardInterrupt:
        pass
    finally:
        viewer.stop()


def reverified(trajectories, problems=None) -> list:
    """The verdict a page may draw: each trajectory verified again against its problem (the
    file's own ``success`` / ``status`` are never shown as they are); without a problem file no
    verdict at all (the page shows the path, unjudged)."""
    import dataclasses

    from elmp.verification.verify import verify

    by_id = {p.id: p for p in problems} if problems is not None else {}
    out = []
    for tr in trajectories:
        p = by_id.get(tr.problem_id)
        if p is not None:
            out.append(verify(p, tr)[0])
        else:
            ex = {k: v for k, v in tr.extras.items() if k not in RESULT_KEYS}  # (an unchecked verdict is dropped)
            out.append(dataclasses.replace(tr, extras=ex))
    return out


def main_view(
    traj_paths: list[str],
    problems_path: str | None = None,
    html: str | None = None,
    host: str = "127.0.0.1",
    port: int = 8080,
    spheres: bool = False,
    scenes=None,
) -> int:
    """``elmp view``: load trajectory files (and the problem file), then write a static page
    (``html``) or serve the live viewer. Trajectories are matched to problems by ``problem_id``;
    bad input raises :class:`elmp.errors.InputError` naming the file and the field."""
    from elmp.problems.io import load_problems
    from elmp.robot.description import get_robot

    if not html:
        _check_port(port)
    ps = load_problems(problems_path) if problems_path else None
    if ps is not None and scenes is not None:  # e.g. --scene-cloud: every verdict is against the scene shown
        import dataclasses

        ps = dataclasses.replace(ps, problems=list(scenes(list(ps.problems))))
    robot = get_robot(ps.robot) if ps is not None else get_robot("panda")
    ids = None if ps is None else {p.id for p in ps}
    trajectories = []
    for path in traj_paths:
        loaded = load_trajectories(path, robot.dof)
        for i, tr in enumerate(loaded):
            if ids is not None and tr.problem_id not in ids:
                field = "problem_id" if len(loaded) == 1 else f"[{i}].problem_id"
                raise InputError(f"no problem with id {tr.problem_id!r} in {problems_path}", field, str(path))
            trajectories.append(tr)
    if not trajectories and ps is None:
        raise InputError("nothing to show: give trajectory files and/or --problems FILE", "TRAJ")
    trajectories = reverified(trajectories, ps)
    if html:
        title = "elmp · " + (", ".join(Path(p).name for p in traj_paths[:3]) or Path(problems_path).name)
        if len(traj_paths) > 3:
            title += f" (+{len(traj_paths) - 3})"
        out = export_html(ps, trajectories or None, html, spheres=spheres, title=title, robot=robot)
        n = len(trajectories) or len(ps)
        what = ("trajectory" if n == 1 else "trajectories") if trajectories else ("problem" if n == 1 else "problems")
        print(f"wrote {out}: {n} {what}, {out.stat().st_size / 1e3:.0f} kB")
        return 0
    view(ps, trajectories or None, host=host, port=port, spheres=spheres, robot=robot)
    return 0


__all__ = ["Viewer", "main_view", "reverified", "start_viewer", "view"]
