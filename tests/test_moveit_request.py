"""A MoveIt request in full, end to end: a pose goal with its own finger opening, an attached tool
and an allowed-collision entry imports, plans, and exports at the request's velocity scaling."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml

from elmp.problems.importers import import_moveit

FORMATS = Path(__file__).resolve().parent / "fixtures" / "formats"


def _request_and_scene(tmp_path: Path) -> tuple[Path, Path]:
    req = yaml.safe_load((FORMATS / "moveit_request_pose_example.yaml").read_text())
    js = req["start_state"]["joint_state"]
    js["position"][7:9] = [0.0375, 0.0375]  # its own finger opening (the example's is 0.035)
    scene = yaml.safe_load((FORMATS / "moveit_scene_attached_example.yaml").read_text())
    names = ["panda_hand", "post", "table"]
    scene["allowed_collision_matrix"] = {
        "entry_names": names,
        "entry_values": [{"enabled": [False, True, False]}, {"enabled": [True, False, False]},
                         {"enabled": [False, False, False]}],
    }  # fmt: skip
    (tmp_path / "request.yaml").write_text(yaml.safe_dump(req))
    (tmp_path / "scene.yaml").write_text(yaml.safe_dump(scene))
    return tmp_path / "scene.yaml", tmp_path / "request.yaml"


def _run(*args, cwd):
    return subprocess.run([sys.executable, "-m", "elmp", *args], cwd=cwd, capture_output=True, text=True, timeout=600)


def test_moveit_pose_request_imports_plans_and_exports_at_its_scaling(tmp_path):
    scene, request = _request_and_scene(tmp_path)
    p = import_moveit(scene, request)
    assert p.extras["gripper_opening"] == 0.0375
    assert p.extras["allowed_contacts"] == [["panda_hand", "post"]]
    assert p.extras["velocity_scale"] == p.extras["acceleration_scale"] == 0.5
    assert p.tool is not None and p.goal_configuration is None
    r = _run("import-problems", str(scene), str(request), "--format", "moveit", "--out", "p.json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = _run("plan", "--problems", "p.json", "--out", "t.json", cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    t = json.loads((tmp_path / "t.json").read_text())
    assert t["status"] == "ok" and t["velocity_scale"] == 0.5
    assert t["configurations"][0] == list(p.start)  # exactly the start it was given
    T = t["time_from_start"]
    assert abs(t["dt"] * (len(T) - 1) - T[-1]) < 1e-9  # dt agrees with the timing
    # the same path at full speed, then exported at 1 kHz at the request's scaling (warned of nothing)
    assert "unknown key" not in r.stderr
    r = _run("export", "t.json", "--problems", "p.json", "--format", "csv", "--out", "full.csv",
             "--velocity-scale", "1", "--acceleration-scale", "1", cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stderr
    r = _run("export", "t.json", "--problems", "p.json", "--format", "csv", "--rate", "1000", "--out", "k.csv",
             cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stderr
    a = np.loadtxt(tmp_path / "full.csv", delimiter=",", skiprows=1)
    k = np.loadtxt(tmp_path / "k.csv", delimiter=",", skiprows=1)
    assert k[-1, 0] > 1.4 * a[-1, 0]  # (time-optimal under halved limits: between √2 and 2 times longer)
    np.testing.assert_allclose(np.diff(k[:-1, 0]), 1e-3, atol=1e-9)
    assert np.array_equal(k[0, 1:8], np.asarray(p.start)) and np.array_equal(k[-1, 1:8], t["configurations"][-1])
    from elmp.robot.description import panda

    v = np.abs(np.diff(k[:, 1:8], axis=0)) / np.diff(k[:, 0])[:, None]
    assert (v <= 0.5 * panda().velocity_limits + 1e-6).all()
    assert (np.abs(k[:, 8:15]) <= 0.5 * panda().velocity_limits + 1e-6).all()
    assert (np.abs(k[:, 15:22]) <= 0.5 * panda().acceleration_limits * 1.05).all()  # (TOPP-RA: at its grid)
