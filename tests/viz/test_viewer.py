"""The live viser viewer: it serves on 127.0.0.1, moves the links to elmp's FK, plays, and stops;
elmp.viz imports without viser."""

import subprocess
import sys
import time
import urllib.error
import urllib.request

import numpy as np
import pytest
import torch

from elmp.geometry.primitives import Box, Cylinder
from elmp.geometry.transforms import quat_to_matrix_np
from elmp.robot.kinematics import Kinematics
from elmp.tools import make_tool
from elmp.types import Pose, Problem, Scene, Trajectory
from elmp.viz.scene_data import linear_path


def _problems(robot):
    scene = Scene(
        (
            Box((0.6, 0.0, 0.2), (1.0, 0.0, 0.0, 0.0), (0.3, 0.5, 0.02), "table"),
            Cylinder((0.55, 0.25, 0.3), (1.0, 0.0, 0.0, 0.0), 0.04, 0.15, "can"),
        )
    )
    target = Pose((0.5, 0.1, 0.45), (0.0, 1.0, 0.0, 0.0))
    a = Problem("viewer-a", "tabletop", scene, make_tool("hammer-2"), tuple(robot.neutral), target)
    b = Problem("viewer-b", "tabletop", Scene(()), None, tuple(robot.neutral), target)
    return [a, b]


def _get(url: str) -> tuple[int, str]:
    with urllib.request.urlopen(url, timeout=10) as r:
        return r.status, r.read().decode("utf-8", "replace")


def test_viewer_serves_follows_fk_plays_and_stops(robot):
    pytest.importorskip("viser", reason="viser is not installed (pip install viser)")
    from elmp.viz.viewer import start_viewer

    problems = _problems(robot)
    q1 = np.clip(robot.neutral + np.array([0.6, 0.3, -0.2, 0.4, 0.1, -0.3, 0.4]), robot.lower, robot.upper)
    path = linear_path(robot.neutral, q1, 12)
    trajs = [Trajectory("viewer-a", path, dt=0.05, planner="linear"), Trajectory("viewer-b", path[:5], dt=0.05)]
    viewer = start_viewer(problems, trajs, port=0, spheres=True, play=False)
    try:
        assert viewer.server.get_host() == "127.0.0.1" and viewer.port > 0
        status, body = _get(viewer.url + "/")
        assert status == 200 and "<html" in body.lower()

        # the link nodes sit at elmp's FK of the waypoint shown
        fk = Kinematics(robot, torch.float64)(torch.as_tensor(path)).numpy()
        idx = [robot.frame_index(n) for n in viewer.visual.frame_names]
        viewer.set_frame(7)
        assert viewer.frame == 7 and viewer.slider.value == 7
        for h, k in zip(viewer.link_handles, idx):
            np.testing.assert_allclose(h.position, fk[7, k, :3, 3], atol=1e-6)
            np.testing.assert_allclose(quat_to_matrix_np(h.wxyz), fk[7, k, :3, :3], atol=1e-6)
        viewer.slider.value = 3  # as if dragged in the browser
        assert viewer.frame == 3
        assert len(viewer._view_nodes) > 0 and len(viewer._sphere_nodes) > viewer.visual.spheres.shape[0]

        # playback advances the slider; the second trajectory has its own length
        viewer.play(True)
        deadline = time.time() + 5
        while viewer.frame == 3 and time.time() < deadline:
            time.sleep(0.02)
        viewer.play(False)
        assert viewer.frame != 3
        viewer.set_view(1)
        assert viewer.view_index == 1 and viewer.slider.max == 4 and viewer.frame == 0
        np.testing.assert_allclose(viewer.link_handles[-1].position, fk[0, idx[-1], :3, 3], atol=1e-6)
    finally:
        viewer.stop()
    with pytest.raises((urllib.error.URLError, ConnectionError, OSError)):
        _get(viewer.url + "/")


def test_elmp_viz_imports_without_viser():
    code = "import sys, elmp.viz; from elmp.viz import main_view, view; sys.exit('viser' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], timeout=120).returncode == 0


def test_view_scene_cloud_verifies_against_the_cloud_shown(tmp_path, capsys):
    """--scene-cloud replaces the problems' scenes: the page draws the cloud, and the verdict it
    shows was computed against that cloud (a verdict is never drawn over another scene)."""
    import json

    import numpy as np

    import elmp
    from elmp.cli import main
    from elmp.viz.scene_data import load_trajectories
    from elmp.viz.viewer import reverified

    [p] = elmp.sample_problems("tabletop", 1, seed=9003)
    np.save(tmp_path / "c.npy", p.scene.sample_surface(4000, np.random.default_rng(0)))
    elmp.save_problems([p], tmp_path / "p.json")
    t = elmp.plan(p, planner="rrtconnect")
    (tmp_path / "t.json").write_text(json.dumps(t.to_dict()))
    assert main(["view", str(tmp_path / "t.json"), "--problems", str(tmp_path / "p.json"), "--scene-cloud",
                 str(tmp_path / "c.npy"), "--html", str(tmp_path / "v.html")]) == 0  # fmt: skip
    assert main(["view", str(tmp_path / "t.json"), "--scene-cloud", str(tmp_path / "c.npy"),
                 "--html", str(tmp_path / "w.html")]) == 2  # fmt: skip
    assert "--problems" in capsys.readouterr().err
    import dataclasses

    from elmp.geometry.cloud import PointCloud, load_cloud
    from elmp.types import Scene

    on_cloud = dataclasses.replace(p, scene=Scene((), {}, PointCloud(load_cloud(tmp_path / "c.npy"))))
    [v] = reverified(load_trajectories(tmp_path / "t.json"), [on_cloud])
    assert v.extras["verified_by"] == "point_cloud" and "status" in v.extras
