"""The static HTML viewer: the page's data equal elmp's FK and the problem, it needs no network,
bad input is named, and headless Chromium draws the robot, the scene and the spheres."""

import base64
import json
import os
import re
import shutil
import subprocess

import numpy as np
import pytest
import torch

from elmp.errors import InputError
from elmp.problems.io import save_problems
from elmp.robot.kinematics import Kinematics
from elmp.types import Problem, Scene, Trajectory
from elmp.viz import export_html, main_view
from elmp.viz.html import COLOURS, decode_frames, read_page_data
from elmp.viz.scene_data import linear_path, load_trajectories

T_WAYPOINTS = 25
DELTA = np.array([0.7, 0.45, -0.3, 0.5, 0.2, -0.35, 0.6])


@pytest.fixture(scope="module")
def problem():
    from elmp.problems.sampling import sample_problems

    [p] = sample_problems("tabletop", 1, seed=0)
    return p


@pytest.fixture(scope="module")
def path(problem, robot):
    q1 = np.clip(np.asarray(problem.start) + DELTA, robot.lower, robot.upper)
    return linear_path(problem.start, q1, T_WAYPOINTS)


@pytest.fixture(scope="module")
def page(problem, path, tmp_path_factory):
    out = tmp_path_factory.mktemp("viz") / "page.html"
    traj = Trajectory(problem.id, path, dt=0.1, planner="linear")
    export_html([problem], [traj], out, spheres=True, title="test page")
    return out


# ----------------------------------------------------------------------------- data, no browser


def test_page_data_are_elmp_fk_and_the_problem(page, problem, path, robot):
    d = read_page_data(page)
    names = [link["name"] for link in d["robot"]["links"]]
    assert names[-1] == robot.tcp and set(robot.collision_links) <= set(names)
    [v] = d["views"]
    assert v["n"] == T_WAYPOINTS and v["problem_id"] == problem.id and v["dt"] == 0.1
    frames = decode_frames(v, len(names))
    fk = Kinematics(robot, torch.float64)(torch.as_tensor(path)).numpy()
    expected = fk[:, [robot.frame_index(n) for n in names]]
    np.testing.assert_allclose(frames, expected, atol=2e-6)
    # the scene: every non-padding obstacle, posed as in the problem
    obstacles = [o for o in problem.scene.obstacles if not o.is_padding]
    assert len(v["obstacles"]) == len(obstacles) > 0
    for o, s in zip(obstacles, v["obstacles"]):
        assert s["type"] == o.type
        np.testing.assert_allclose(np.array(s["m"]).reshape(3, 4), o.T[:3], atol=1e-6)
    assert len(v["tool"]) == len(problem.tool.primitives)
    np.testing.assert_allclose(np.array(v["target"]).reshape(3, 4), problem.target.matrix[:3], atol=1e-6)
    # the ghost hand sits at the target: its TCP-relative pose is the robot's own
    hand = names.index("panda_hand")
    [(k, m)] = [g for g in v["ghost"] if g[0] == hand]
    T_tcp_hand = np.linalg.inv(fk[0, robot.frame_index(robot.tcp)]) @ fk[0, robot.frame_index("panda_hand")]
    np.testing.assert_allclose(np.array(m).reshape(3, 4), (problem.target.matrix @ T_tcp_hand)[:3], atol=1e-6)


def test_page_meshes_spheres_and_self_containment(page, problem, model):
    d = read_page_data(page)
    links = [link for link in d["robot"]["links"] if "faces" in link]
    triangles = sum(len(base64.b64decode(link["faces"])) // (3 * link["index_bytes"]) for link in links)
    assert 1000 < triangles < 6000
    assert len(d["robot"]["spheres"]) == model.num_robot_spheres
    assert len(d["views"][0]["tool_spheres"]) == len(problem.tool.spheres)
    text = page.read_text(encoding="utf-8")
    assert not re.search(r"<(script|img|link|iframe)[^>]*\s(src|href)=", text, re.I)
    assert "://" not in text and "import(" not in text
    assert page.stat().st_size < 400_000


def test_bigger_meshes_are_decimated_to_the_budget(robot):
    from elmp.robot.spheres import load_link_mesh
    from elmp.viz.scene_data import robot_visual

    full = robot_visual(robot)
    small = robot_visual(robot, max_triangles=1500)
    assert full.n_triangles == 3472 and small.n_triangles <= 1500
    for name, a, b in zip(full.frame_names, full.meshes, small.meshes):
        if a is None:
            continue
        assert 0 < b.n_triangles <= a.n_triangles and b.faces.max() < len(b.vertices)
        lo, hi = load_link_mesh(robot, name).bounds  # merged vertices stay inside the link's box
        assert np.all(b.vertices >= lo - 1e-6) and np.all(b.vertices <= hi + 1e-6)


def test_problem_without_trajectory_and_without_spheres(problem, path, tmp_path, robot):
    one = export_html(problem, Trajectory(problem.id, path), tmp_path / "one.html")  # one, not in a list
    assert read_page_data(one)["views"][0]["n"] == T_WAYPOINTS
    out = export_html(problem, None, tmp_path / "start.html")
    [v] = read_page_data(out)["views"]
    d = read_page_data(out)
    assert v["n"] == 1 and v["tool_spheres"] == [] and d["robot"]["spheres"] == []
    names = [link["name"] for link in d["robot"]["links"]]
    fk = Kinematics(robot, torch.float64)(torch.as_tensor([problem.start])).numpy()
    np.testing.assert_allclose(decode_frames(v, len(names))[0, -1], fk[0, -1], atol=2e-6)


def test_bad_trajectories_name_the_field(problem, path, tmp_path):
    with pytest.raises(InputError) as e:
        export_html([problem], [Trajectory("nope", path)], tmp_path / "x.html")
    assert e.value.field == "trajectories[0].problem_id"
    with pytest.raises(InputError) as e:
        export_html([problem], [Trajectory(problem.id, path[:, :6])], tmp_path / "x.html")
    assert e.value.field == "trajectories[0].configurations[0]"
    bad = path.copy()
    bad[3, 2] = np.nan
    with pytest.raises(InputError) as e:
        export_html([problem], [Trajectory(problem.id, bad)], tmp_path / "x.html")
    assert e.value.field == "trajectories[0].configurations[3][2]"
    with pytest.raises(InputError) as e:
        export_html([problem], [Trajectory(problem.id, path, dt=0.0)], tmp_path / "x.html")
    assert e.value.field == "trajectories[0].dt"
    assert not (tmp_path / "x.html").exists()


def test_main_view_reads_files_and_names_file_and_field(problem, path, tmp_path, capsys):
    problems = tmp_path / "p.json"
    save_problems([problem], problems)
    good = tmp_path / "t.json"
    good.write_text(json.dumps(Trajectory(problem.id, path, planner="linear").to_dict()))
    [tr] = load_trajectories(good)
    np.testing.assert_array_equal(tr.configurations, path)
    out = tmp_path / "v.html"
    assert main_view([str(good)], str(problems), str(out)) == 0
    assert read_page_data(out)["views"][0]["n"] == T_WAYPOINTS
    assert "wrote" in capsys.readouterr().out

    def fails(doc, field):
        f = tmp_path / "bad.json"
        f.write_text(doc if isinstance(doc, str) else json.dumps(doc))
        with pytest.raises(InputError) as e:
            main_view([str(f)], str(problems), str(tmp_path / "bad.html"))
        assert e.value.field == field and e.value.source == str(f), str(e.value)

    base = Trajectory(problem.id, path).to_dict()
    fails({**base, "problem_id": "missing-0001"}, "problem_id")
    fails({k: v for k, v in base.items() if k != "problem_id"}, "problem_id")
    fails({**base, "configurations": [q[:6] for q in path.tolist()]}, "configurations[0]")
    nan = path.tolist()
    nan[4][1] = float("nan")
    fails(json.dumps({**base, "configurations": nan}), "configurations[4][1]")  # json writes NaN
    fails({**base, "format": "elmp.trajectory/9"}, "format")
    fails([base, {**base, "dt": -1}], "[1].dt")
    with pytest.raises(InputError):
        main_view([], None, str(tmp_path / "none.html"))


# ----------------------------------------------------------------------------- headless Chromium


def _chromium() -> str | None:
    for name in (os.environ.get("ELMP_CHROMIUM"), "chromium", "chromium-browser", "google-chrome", "headless_shell"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def _screenshot(html, png, tmp_path, fragment="frame=0", size=(800, 600)):
    exe = _chromium()
    if exe is None:
        pytest.skip("no Chromium binary (chromium, chromium-browser, google-chrome) on PATH: cannot render the page")
    cmd = [
        exe, "--headless", "--no-sandbox", "--no-first-run", "--hide-scrollbars", "--mute-audio",
        "--use-angle=swiftshader", "--enable-unsafe-swiftshader", f"--user-data-dir={tmp_path / 'profile'}",
        f"--window-size={size[0]},{size[1]}", f"--screenshot={png}", f"file://{html}#{fragment}&ui=0",
    ]  # fmt: skip
    subprocess.run(cmd, capture_output=True, timeout=90)
    assert png.exists(), f"Chromium wrote no screenshot: {' '.join(cmd)}"
    from PIL import Image

    return np.asarray(Image.open(png).convert("RGB")).astype(np.float64) / 255.0


def _hue_sat(rgb):
    mx, mn = rgb.max(-1), rgb.min(-1)
    c = np.maximum(mx - mn, 1e-9)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    h = np.where(mx == r, ((g - b) / c) % 6, np.where(mx == g, (b - r) / c + 2, (r - g) / c + 4)) * 60
    return h, (mx - mn) / np.maximum(mx, 1e-9)


def _fraction(img, colour: str, tol_deg: float = 8.0) -> float:
    """Share of pixels with the hue of COLOURS[colour] (any shading) and most of its saturation."""
    h0, s0 = _hue_sat(np.array(COLOURS[colour])[None])
    h, s = _hue_sat(img)
    dh = np.abs((h - h0[0] + 180) % 360 - 180)
    return float(np.mean((dh < tol_deg) & (s > 0.6 * s0[0])))


def _background(img) -> float:
    return float(np.mean(np.all(np.abs(img - np.array(COLOURS["background"])) < 3 / 255, axis=-1)))


def test_chromium_draws_robot_scene_and_spheres(page, problem, path, tmp_path):
    img = _screenshot(page, tmp_path / "scene.png", tmp_path)
    robot, scene, bg = _fraction(img, "robot"), _fraction(img, "scene"), _background(img)
    assert robot > 0.005 and scene > 0.05 and bg > 0.2, (robot, scene, bg)
    assert _fraction(img, "spheres") < 0.001  # spheres are off by default
    assert _fraction(img, "tool") > 0.0003  # the tool in the gripper

    # the same problem without obstacles, collision spheres shown: spheres, no scene-coloured pixel
    empty = Problem("empty-0", problem.env, Scene(()), problem.tool, problem.start, problem.target)
    html = export_html([empty], [path], tmp_path / "empty.html", spheres=True)
    img = _screenshot(html, tmp_path / "empty.png", tmp_path, fragment="frame=0&spheres=1")
    assert _fraction(img, "scene") == 0.0
    assert _fraction(img, "spheres", tol_deg=12) > 0.01 and _background(img) > 0.3


def test_hostile_text_in_the_data_cannot_break_the_page(problem, tmp_path):
    """An id that would open a comment and a script inside the embedded JSON (only "</" was
    escaped, and the page rendered nothing): every <, > and & is a JSON escape now."""
    from dataclasses import replace

    from elmp.viz.html import render_html

    evil = replace(problem, id="x<!--<script>alert(1)</script>&amp;")
    page = render_html([evil], title="t")
    data = re.search(r'<script id="elmp-data" type="application/json">(.*?)</script>', page, re.S).group(1)
    assert "<" not in data and ">" not in data and "&" not in data
    assert read_page_data(page)["views"][0]["problem_id"] == evil.id
    assert page.count("<script") == render_html([problem], title="t").count("<script")  # nothing injected


def test_the_page_shows_the_verdict_the_path_and_the_first_collision(problem, path, tmp_path):
    """A verified colliding path: the verdict (status, waypoint, pair) is in the page data, the
    obstacle hit is drawn in the collision colour, and the TCP path is drawn; a path without
    verification says so."""
    from dataclasses import replace

    from elmp.geometry.primitives import Box
    from elmp.verification.verify import verify

    robot = __import__("elmp").panda()
    F = Kinematics(robot, torch.float64).forward(torch.as_tensor(path[-1:]))
    tcp = F[0, robot.frame_index(robot.tcp), :3, 3].numpy()
    block = Box(tuple(tcp), (1.0, 0.0, 0.0, 0.0), (0.03, 0.03, 0.03), "block")  # where the path ends
    hit = replace(problem, scene=Scene((block,)))
    claimed = Trajectory(problem.id, path, planner="test", extras={"success": True, "reason": "ok",
                                                                    "has_trajectory": True})  # fmt: skip
    tr, _ = verify(hit, claimed)
    html = export_html([hit], [tr, claimed], tmp_path / "v.html")
    views = read_page_data(html)["views"]
    vd = views[0]["verdict"]
    assert vd["status"] == "env_collision" and vd["success"] is False and vd["collision"]["pair"][1] == "block"
    assert vd["collision"]["obstacle"] == 0 and vd["collision"]["waypoint"] > 0
    assert views[1]["verdict"] is None  # never verified: the page says "not verified"
    img = _screenshot(html, tmp_path / "v.png", tmp_path, fragment="frame=last")
    assert _fraction(img, "collision") > 0.001  # the obstacle hit, and the marker
    assert _fraction(img, "scene") == 0.0  # the only obstacle is the one hit

    no_path = _screenshot(html, tmp_path / "np.png", tmp_path, fragment="frame=last&path=0")  # the same view
    changed = np.abs(img - no_path).max(-1) > 0.1
    assert changed.sum() > 20 and img[changed].max(-1).mean() < no_path[changed].max(-1).mean()  # a dark line


def test_a_point_cloud_scene_is_drawn_as_points(problem, path, tmp_path):
    """A cloud sampled on the problem's primitives: the page carries (a sample of) its points and
    Chromium draws them in the scene colour; a collision with the cloud turns them red."""
    from dataclasses import replace

    from elmp.geometry.cloud import PointCloud
    from elmp.viz.scene_data import MAX_SHOWN_POINTS

    pts = problem.scene.sample_surface(MAX_SHOWN_POINTS + 5000, np.random.default_rng(0))
    cloudy = replace(problem, scene=Scene((), {}, PointCloud(pts)))
    html = export_html([cloudy], [path], tmp_path / "c.html")
    v = read_page_data(html)["views"][0]
    shown = np.frombuffer(base64.b64decode(v["cloud"]["points"]), dtype="<f4").reshape(-1, 3)
    assert v["cloud"]["n"] == MAX_SHOWN_POINTS == len(shown) and v["obstacles"] == []
    from scipy.spatial import cKDTree

    assert cKDTree(pts).query(shown)[0].max() < 1e-6  # its own points (float32)
    img = _screenshot(html, tmp_path / "c.png", tmp_path)
    assert _fraction(img, "scene") > 0.01 and _fraction(img, "collision") < 1e-4  # a few blended pixels at most


def test_the_page_plays_by_time_from_start(problem, path, tmp_path):
    """The viewer's clock is the trajectory's timing (not its dt): the page carries the waypoints'
    times, and without a timing every dt."""
    from elmp.timing import with_timing

    timed = with_timing(Trajectory(problem.id, path, dt=0.1, planner="linear"))
    out = tmp_path / "timed.html"
    export_html([problem], [timed], out)
    [v] = read_page_data(out)["views"]
    np.testing.assert_allclose(v["times"], timed.extras["time_from_start"], atol=1e-4)
    assert v["times"][-1] > 0 and v["times"] != [round(0.1 * k, 4) for k in range(len(path))]
    plain = tmp_path / "plain.html"
    export_html([problem], [Trajectory(problem.id, path, dt=0.1)], plain)
    [v] = read_page_data(plain)["views"]
    np.testing.assert_allclose(v["times"], 0.1 * np.arange(len(path)), atol=1e-9)
    assert "data.times" in out.read_text()  # the script's clock reads them
