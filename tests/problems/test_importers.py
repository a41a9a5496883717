"""Importers of robometrics and MoveIt problem files, on copies of the shared format examples."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from elmp.errors import InputError
from elmp.geometry.primitives import Box, Cylinder
from elmp.geometry.transforms import quat_to_matrix_np, rotation_angle_between_np
from elmp.problems.importers import import_moveit, import_problem_files, import_robometrics
from elmp.problems.io import load_problems, save_problems
from elmp.robot.description import PANDA_TCP_OFFSET, panda
from elmp.robot.kinematics import Kinematics

HERE = Path(__file__).resolve()
FORMATS = HERE.parents[1] / "fixtures" / "formats"  # copies of <root>/shared/formats
SHARED_FORMATS = HERE.parents[3] / "shared" / "formats"
ROBOMETRICS = FORMATS / "robometrics_demo_set.yaml"
SCENE = FORMATS / "moveit_scene_example.yaml"
REQUEST = FORMATS / "moveit_request_example.yaml"
ATTACHED = FORMATS / "moveit_scene_attached_example.yaml"
POSE_REQUEST = FORMATS / "moveit_request_pose_example.yaml"
SET = "bookshelf_small_panda"


def _yaml(path):
    with open(path, encoding="utf-8") as f:
        return yaml.safe_load(f)


def _dump(path: Path, doc) -> Path:
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    return path


def _fk(q, frame="tcp") -> np.ndarray:
    kin = Kinematics(panda(), torch.float64)
    return kin.frame(torch.as_tensor(np.atleast_2d(q), dtype=torch.float64), frame).numpy()


def _R(pose) -> np.ndarray:
    return quat_to_matrix_np(pose.quaternion)


@pytest.mark.parametrize("name", [ROBOMETRICS.name, SCENE.name, REQUEST.name, ATTACHED.name, POSE_REQUEST.name])
def test_fixture_copies_are_the_shared_files(name):
    """The copies carry the SHA-256 of the shared files they were copied from (SHA256SUMS, written
    beside them): the copy must match it on every checkout, and where the shared/ folder sits next
    to the repository (the developers' workspace) the shared file must too — a drift either way
    fails instead of being skipped on a fresh clone."""
    import hashlib

    sums = dict(line.split()[::-1] for line in (FORMATS / "SHA256SUMS").read_text().splitlines() if line.strip())
    assert hashlib.sha256((FORMATS / name).read_bytes()).hexdigest() == sums[name]
    if SHARED_FORMATS.is_dir():
        assert hashlib.sha256((SHARED_FORMATS / name).read_bytes()).hexdigest() == sums[name], "shared/ changed"


# ----------------------------------------------------------------------------- robometrics


@pytest.fixture(scope="module")
def robometrics():
    return import_robometrics(ROBOMETRICS)


def test_robometrics_count_ids_and_envs(robometrics):
    raw = _yaml(ROBOMETRICS)
    assert list(raw) == [SET]
    assert len(robometrics) == len(raw[SET]) == 5
    assert [p.id for p in robometrics] == [f"{SET}-{i:04d}" for i in range(5)]
    assert {p.env for p in robometrics} == {f"external/{SET}"}
    assert all(p.tool is None and p.hard is False for p in robometrics)


def test_robometrics_first_problem_obstacles(robometrics):
    obs = robometrics[0].scene.obstacles
    assert len(obs) == 8  # 5 cuboids + 3 cylinders in the file
    assert [o.name for o in obs] == [
        "cube0",
        "cube1",
        "cube2",
        "cube3",
        "cube_robot_stand",
        "cylinder0",
        "cylinder1",
        "cylinder2",
    ]
    assert [type(o) for o in obs] == [Box] * 5 + [Cylinder] * 3
    cube0, cube2, stand, cyl0 = obs[0], obs[2], obs[4], obs[5]
    # dims are full sizes -> half extents; pose is [x, y, z, qw, qx, qy, qz]
    np.testing.assert_allclose(cube0.half_extents, (0.6, 0.5, 0.02), rtol=0, atol=1e-15)
    np.testing.assert_allclose(cube2.half_extents, (0.6, 0.02, 0.17), rtol=0, atol=1e-15)
    np.testing.assert_allclose(stand.half_extents, (0.15, 0.125, 0.4), rtol=0, atol=1e-15)
    assert cube0.center == (0.5896088862799895, -1.012333107355894, 0.2179866994332423)
    n = math.hypot(0.8521017127688338, 0.5233762232815127)
    np.testing.assert_allclose(cube0.quaternion, (0.8521017127688338 / n, 0, 0, -0.5233762232815127 / n), atol=1e-15)
    assert stand.center == (-0.05, 0.0, -0.4) and stand.quaternion == (1.0, 0.0, 0.0, 0.0)
    assert cyl0.center == (0.2477726773362563, -1.073506349336661, 0.2979866994332424)
    assert cyl0.radius == pytest.approx(0.01, abs=1e-15) and cyl0.height == 0.14
    np.testing.assert_allclose(cyl0.quaternion, cube0.quaternion, atol=1e-15)


def test_robometrics_start_goal_and_target(robometrics):
    raw = _yaml(ROBOMETRICS)[SET]
    for p, e in zip(robometrics, raw, strict=True):
        assert p.start == tuple(e["start"]) == (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)
        np.testing.assert_allclose(p.goal_configuration, e["goal_ik"][0], rtol=0, atol=1e-6)  # clip tolerance
        T = _fk(e["goal_ik"][0])[0]
        np.testing.assert_allclose(p.target.position, T[:3, 3], rtol=0, atol=1e-9)
        assert rotation_angle_between_np(_R(p.target), T[:3, :3]) < 1e-9
        assert p.extras["robometrics"]["goal_pose"] == e["goal_pose"]  # original kept
        assert p.extras["robometrics"]["goal_ik"] == e["goal_ik"]
    assert robometrics[0].goal_configuration == tuple(raw[0]["goal_ik"][0])


def test_robometrics_goal_pose_is_panda_hand_wxyz(robometrics):
    """goal_pose = FK(goal_ik[0]) of panda_hand, quaternion w, x, y, z (to float32 precision);
    our TCP target is the same orientation, 0.1034 m further along the hand's z axis."""
    for p in robometrics:
        gp = p.extras["robometrics"]["goal_pose"]
        assert gp["frame"] == "panda_hand"
        T_hand = _fk(p.goal_configuration, "panda_hand")[0]
        R_wxyz = quat_to_matrix_np(gp["quaternion_wxyz"])
        w, x, y, z = gp["quaternion_wxyz"]
        R_xyzw = quat_to_matrix_np([z, w, x, y])  # the same four numbers read as x, y, z, w
        assert np.linalg.norm(T_hand[:3, 3] - gp["position_xyz"]) < 1e-6
        assert rotation_angle_between_np(T_hand[:3, :3], R_wxyz) < 1e-5
        assert rotation_angle_between_np(T_hand[:3, :3], R_xyzw) > math.radians(170)
        # the TCP offset between the file's pose and our target
        expected = np.asarray(gp["position_xyz"]) + PANDA_TCP_OFFSET * R_wxyz[:, 2]
        np.testing.assert_allclose(p.target.position, expected, rtol=0, atol=1e-5)
        assert rotation_angle_between_np(_R(p.target), R_wxyz) < 1e-5
        assert np.linalg.norm(np.asarray(p.target.position) - gp["position_xyz"]) == pytest.approx(0.1034, abs=1e-5)
        err = p.extras["goal_pose_fk_error"]
        assert err["frame"] == "panda_hand" and err["position_m"] < 1e-6 and err["orientation_rad"] < 1e-5


def test_robometrics_round_trip(tmp_path, robometrics):
    ps = import_problem_files([str(ROBOMETRICS)], "robometrics")
    assert ps.problems == robometrics and ps.robot == "panda"
    save_problems(ps, tmp_path / "rm.json")
    loaded = load_problems(tmp_path / "rm.json")
    assert loaded.problems == robometrics
    assert [p.extras for p in loaded] == [p.extras for p in robometrics]


def _robometrics_case(tmp_path, mutate, name="bad.yaml") -> Path:
    doc = _yaml(ROBOMETRICS)
    mutate(doc[SET])
    return _dump(tmp_path / name, doc)


ROBOMETRICS_BAD = {
    "missing_start": (lambda s: s[0].pop("start"), f"{SET}[0].start", "missing required field"),
    "missing_goal_ik": (lambda s: s[1].pop("goal_ik"), f"{SET}[1].goal_ik", "missing required field"),
    "empty_goal_ik": (lambda s: s[1].update(goal_ik=[]), f"{SET}[1].goal_ik", "non-empty list"),
    "start_out_of_limits": (
        lambda s: s[2]["start"].__setitem__(3, 0.0),
        f"{SET}[2].start[3]",
        "outside limits",
    ),
    "start_slightly_out": (
        lambda s: s[0]["start"].__setitem__(5, -0.0175 - 1e-4),
        f"{SET}[0].start[5]",
        "by 0.0001",
    ),
    "goal_out_of_limits": (
        lambda s: s[0]["goal_ik"][0].__setitem__(0, 3.0),
        f"{SET}[0].goal_ik[0][0]",
        "outside limits",
    ),
    "start_wrong_length": (lambda s: s[0].update(start=[0.0] * 8), f"{SET}[0].start", "expected 7 numbers"),
    "nan_dims": (
        lambda s: s[0]["obstacles"]["cuboid"]["cube1"]["dims"].__setitem__(2, float("nan")),
        f"{SET}[0].obstacles.cuboid.cube1.dims[2]",
        "finite",
    ),
    "zero_radius": (
        lambda s: s[0]["obstacles"]["cylinder"]["cylinder2"].update(radius=0.0),
        f"{SET}[0].obstacles.cylinder.cylinder2.radius",
        "positive",
    ),
    "bad_pose_quaternion": (
        lambda s: s[0]["obstacles"]["cuboid"]["cube0"]["pose"].__setitem__(3, 2.0),
        f"{SET}[0].obstacles.cuboid.cube0.pose[3:7]",
        "unit norm",
    ),
    "missing_dims": (
        lambda s: s[0]["obstacles"]["cuboid"]["cube0"].pop("dims"),
        f"{SET}[0].obstacles.cuboid.cube0.dims",
        "missing",
    ),
    "mesh_obstacle": (
        lambda s: s[0]["obstacles"].update(mesh={"m": {"file_path": "x.obj"}}),
        f"{SET}[0].obstacles.mesh",
        "unsupported obstacle type",
    ),
    "other_world_frame": (
        lambda s: s[4].update(world_frame="camera"),
        f"{SET}[4].world_frame",
        "not the robot base",
    ),
    "problem_not_mapping": (lambda s: s.__setitem__(3, [1, 2]), f"{SET}[3]", "expected an object"),
}


@pytest.mark.parametrize("case", sorted(ROBOMETRICS_BAD))
def test_robometrics_bad_input(tmp_path, case):
    mutate, field, phrase = ROBOMETRICS_BAD[case]
    path = _robometrics_case(tmp_path, mutate, f"rm_{case}.yaml")
    with pytest.raises(InputError) as ei:
        import_robometrics(path)
    assert ei.value.field == field
    assert f"{path}: {field}: " in str(ei.value)
    assert phrase in str(ei.value)


def test_robometrics_tiny_violation_is_clipped_and_recorded(tmp_path):
    path = _robometrics_case(tmp_path, lambda s: s[0]["goal_ik"][0].__setitem__(4, 2.8973 + 5e-7))
    p = import_robometrics(path)[0]
    assert p.goal_configuration[4] == 2.8973
    assert p.extras["clipped_to_limits"] == [f"{SET}[0].goal_ik[0][4]"]
    with pytest.raises(InputError, match=r"goal_ik\[0\]\[4\]"):
        import_robometrics(path, clip_tol=1e-7)
    path = _robometrics_case(tmp_path, lambda s: s[0]["start"].__setitem__(5, -0.0176), "b.yaml")
    p = import_robometrics(path, clip_tol=1e-3)[0]
    assert p.start[5] == -0.0175 and p.extras["clipped_to_limits"] == [f"{SET}[0].start[5]"]


def test_robometrics_file_errors(tmp_path):
    with pytest.raises(InputError, match=r"missing\.yaml: YAML file not found"):
        import_robometrics(tmp_path / "missing.yaml")
    bad = HERE.parents[1] / "fixtures" / "bad" / "bad_syntax.yaml"
    with pytest.raises(InputError) as ei:
        import_robometrics(bad)
    assert str(ei.value).startswith(f"{bad}: not valid YAML: ") and "line 3, column 10" in str(ei.value)
    top = _dump(tmp_path / "top.yaml", [1, 2])
    with pytest.raises(InputError, match=r"top\.yaml: <root>: expected an object"):
        import_robometrics(top)
    not_list = _dump(tmp_path / "nl.yaml", {"s": {"a": 1}})
    with pytest.raises(InputError, match=r"nl\.yaml: s: expected a list"):
        import_robometrics(not_list)


# ----------------------------------------------------------------------------- MoveIt


@pytest.fixture(scope="module")
def moveit():
    return import_moveit(SCENE, REQUEST)


def test_moveit_obstacles(moveit):
    obs = moveit.scene.obstacles
    assert len(obs) == 3 == len(_yaml(SCENE)["world"]["collision_objects"])
    table, post, shelf = obs
    assert (table.name, post.name, shelf.name) == ("table", "post", "shelf_top")
    assert isinstance(table, Box) and isinstance(post, Cylinder) and isinstance(shelf, Box)
    np.testing.assert_allclose(table.half_extents, (0.4, 0.6, 0.025), rtol=0, atol=1e-15)  # full sizes halved
    np.testing.assert_allclose(table.center, (0.65, 0.0, 0.2), atol=1e-15)
    np.testing.assert_allclose(table.quaternion, (1.0, 0.0, 0.0, 0.0), atol=1e-15)
    # cylinder dimensions are [height, radius]
    assert post.height == pytest.approx(0.3, abs=1e-15) and post.radius == pytest.approx(0.04, abs=1e-15)
    # orientation [0, 0, 0.0998, 0.9950] is x, y, z, w -> w, x, y, z
    n = math.hypot(0.0998, 0.9950)
    np.testing.assert_allclose(post.quaternion, (0.9950 / n, 0.0, 0.0, 0.0998 / n), atol=1e-12)
    np.testing.assert_allclose(post.center, (0.55, 0.25, 0.375), atol=1e-15)
    n = math.hypot(0.0499, 0.9988)
    np.testing.assert_allclose(shelf.quaternion, (0.9988 / n, 0.0, 0.0, -0.0499 / n), atol=1e-12)
    np.testing.assert_allclose(shelf.half_extents, (0.175, 0.3, 0.01), atol=1e-15)


def test_moveit_start_goal_target(moveit):
    assert moveit.start == (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)  # fingers dropped
    assert moveit.goal_configuration == (-0.42, 0.31, -0.12, -2.05, 0.08, 2.33, 0.41)
    T = _fk(moveit.goal_configuration)[0]
    np.testing.assert_allclose(moveit.target.position, T[:3, 3], rtol=0, atol=1e-12)
    assert rotation_angle_between_np(_R(moveit.target), T[:3, :3]) < 1e-9
    assert moveit.id == "moveit_request_example" and moveit.env == "external/moveit" and moveit.tool is None
    assert moveit.extras["moveit"]["planner_id"] == "RRTConnect"


def test_moveit_object_pose_composes_with_primitive_pose(tmp_path):
    scene = _yaml(SCENE)
    s = math.sqrt(0.5)
    scene["world"]["collision_objects"][0]["pose"] = {
        "position": {"x": 1.0, "y": 0.0, "z": 0.0},
        "orientation": {"x": 0.0, "y": 0.0, "z": s, "w": s},
    }
    scene["world"]["collision_objects"][1]["primitive_poses"][0] = {
        "position": {"x": 0.55, "y": 0.25, "z": 0.375},
        "orientation": {"x": 0, "y": 0, "z": 0.0998, "w": 0.9950},
    }
    p = import_moveit(_dump(tmp_path / "s.yaml", scene), REQUEST)
    table, post = p.scene.obstacles[:2]
    np.testing.assert_allclose(table.center, (1.0, 0.65, 0.2), atol=1e-12)  # Rz(90) @ (0.65, 0, 0.2) + (1, 0, 0)
    np.testing.assert_allclose(table.quaternion, (s, 0.0, 0.0, s), atol=1e-12)
    n = math.hypot(0.0998, 0.9950)
    np.testing.assert_allclose(post.quaternion, (0.9950 / n, 0.0, 0.0, 0.0998 / n), atol=1e-12)


def test_moveit_numeric_shape_types_and_frames(tmp_path):
    scene = _yaml(SCENE)
    objs = scene["world"]["collision_objects"]
    objs[0]["primitives"][0]["type"] = 1  # shape_msgs BOX
    objs[1]["primitives"][0]["type"] = "CYLINDER"
    objs[0]["header"] = {"frame_id": "world"}
    objs[1]["header"] = {"frame_id": "/panda_link0"}
    objs[2]["header"] = {"frame_id": "table_frame"}
    scene["fixed_frame_transforms"] = [
        {
            "header": {"frame_id": "panda_link0"},
            "child_frame_id": "table_frame",
            "transform": {
                "translation": {"x": 0, "y": 0, "z": 0},
                "rotation": {"x": 0, "y": 0, "z": 0, "w": 1},
            },
        }
    ]
    objs.append(
        {
            "id": "ball",
            "primitives": [{"type": "sphere", "dimensions": [0.05]}],
            "primitive_poses": [{"position": [0.4, 0.0, 0.8], "orientation": [0, 0, 0, 0]}],
        }
    )
    p = import_moveit(_dump(tmp_path / "s.yaml", scene), REQUEST)
    assert [o.type for o in p.scene.obstacles] == ["box", "cylinder", "box", "sphere"]
    assert p.scene.obstacles[3].radius == 0.05 and p.scene.obstacles[3].center == (0.4, 0.0, 0.8)


def _moveit_case(tmp_path, scene_fn=None, request_fn=None):
    scene, req = _yaml(SCENE), _yaml(REQUEST)
    if scene_fn:
        scene_fn(scene)
    if request_fn:
        request_fn(req)
    return _dump(tmp_path / "scene_bad.yaml", scene), _dump(tmp_path / "request_bad.yaml", req)


def _objs(s):
    return s["world"]["collision_objects"]


MOVEIT_BAD_SCENE = {
    "other_frame": (
        lambda s: _objs(s)[1].update(header={"frame_id": "camera_link"}),
        "world.collision_objects[1].header.frame_id",
        "not the robot base",
    ),
    "non_identity_fixed_frame": (
        lambda s: (
            _objs(s)[1].update(header={"frame_id": "cam"}),
            s.update(
                fixed_frame_transforms=[
                    {
                        "header": {"frame_id": "world"},
                        "child_frame_id": "cam",
                        "transform": {"translation": [0.1, 0, 0], "rotation": [0, 0, 0, 1]},
                    }
                ]
            ),
        ),
        "world.collision_objects[1].header.frame_id",
        "identity",
    ),
    "cone": (
        lambda s: _objs(s)[2]["primitives"][0].update(type="cone"),
        "world.collision_objects[2].primitives[0].type",
        "unsupported primitive type",
    ),
    "cylinder_dims_length": (
        lambda s: _objs(s)[1]["primitives"][0].update(dimensions=[0.3]),
        "world.collision_objects[1].primitives[0].dimensions",
        "expected 2 numbers",
    ),
    "negative_box": (
        lambda s: _objs(s)[0]["primitives"][0]["dimensions"].__setitem__(1, -1.2),
        "world.collision_objects[0].primitives[0].dimensions[1]",
        "positive",
    ),
    "pose_count": (
        lambda s: _objs(s)[0].update(primitive_poses=[]),
        "world.collision_objects[0].primitive_poses",
        "1 primitives but 0 primitive_poses",
    ),
    "bad_orientation": (
        lambda s: _objs(s)[1]["primitive_poses"][0].update(orientation=[0, 0, 0.5, 0.5]),
        "world.collision_objects[1].primitive_poses[0].orientation",
        "(x, y, z, w) must have unit",
    ),
    "missing_position": (
        lambda s: _objs(s)[2]["primitive_poses"][0].pop("position"),
        "world.collision_objects[2].primitive_poses[0].position",
        "missing",
    ),
    "mesh": (
        lambda s: _objs(s)[0].update(meshes=[{"vertices": []}], mesh_poses=[{"position": [0, 0, 0]}]),
        "world.collision_objects[0].meshes[0].vertices",
        "expected a non-empty list",
    ),
    "no_world": (lambda s: s.pop("world"), "world", "not a MoveIt planning scene"),
    "remove_operation": (
        lambda s: _objs(s)[0].update(operation="remove"),
        "world.collision_objects[0].operation",
        "unsupported operation",
    ),
    "objects_not_list": (
        lambda s: s["world"].update(collision_objects={"a": 1}),
        "world.collision_objects",
        "expected a list",
    ),
    "other_robot": (lambda s: s.update(robot_model_name="ur5e"), "robot_model_name", "not 'panda'"),
}


@pytest.mark.parametrize("case", sorted(MOVEIT_BAD_SCENE))
def test_moveit_bad_scene(tmp_path, case):
    fn, field, phrase = MOVEIT_BAD_SCENE[case]
    scene, req = _moveit_case(tmp_path, scene_fn=fn)
    with pytest.raises(InputError) as ei:
        import_moveit(scene, req)
    assert ei.value.field == field and ei.value.source == str(scene)
    assert f"{scene}: {field}: " in str(ei.value) and phrase in str(ei.value)


def _jcs(r):
    return r["goal_constraints"][0]["joint_constraints"]


MOVEIT_BAD_REQUEST = {
    "no_goal": (lambda r: r.pop("goal_constraints"), "goal_constraints", "missing required field"),
    "empty_goal": (lambda r: r.update(goal_constraints=[]), "goal_constraints", "non-empty"),
    "pose_goal_without_orientation": (
        lambda r: r["goal_constraints"].__setitem__(0, {"position_constraints": [{"link_name": "hand"}]}),
        "goal_constraints[0].orientation_constraints",
        "needs a orientation constraint",
    ),
    "no_goal_kind": (
        lambda r: r["goal_constraints"].__setitem__(0, {"name": "nothing"}),
        "goal_constraints[0].joint_constraints",
        "a joint configuration or a pose",
    ),
    "goal_joint_twice": (
        lambda r: _jcs(r).append(dict(_jcs(r)[0])),
        "goal_constraints[0].joint_constraints[7].joint_name",
        "constrained twice",
    ),
    "goal_joint_missing": (
        lambda r: _jcs(r).pop(2),
        "goal_constraints[0].joint_constraints",
        "missing arm joints ['panda_joint3']",
    ),
    "goal_out_of_limits": (
        lambda r: _jcs(r)[3].update(position=0.5),
        "goal_constraints[0].joint_constraints[3].position",
        "outside limits",
    ),
    "goal_nan": (
        lambda r: _jcs(r)[6].update(position=float("nan")),
        "goal_constraints[0].joint_constraints[6].position",
        "finite",
    ),
    "start_joint_missing": (
        lambda r: r["start_state"]["joint_state"]["name"].__setitem__(2, "elbow"),
        "start_state.joint_state.name",
        "missing arm joints ['panda_joint3']",
    ),
    "start_lengths": (
        lambda r: r["start_state"]["joint_state"]["position"].pop(),
        "start_state.joint_state.position",
        "9 joint names but 8 positions",
    ),
    "start_out_of_limits": (
        lambda r: r["start_state"]["joint_state"]["position"].__setitem__(1, 2.0),
        "start_state.joint_state.position[1]",
        "outside limits",
    ),
}


@pytest.mark.parametrize("case", sorted(MOVEIT_BAD_REQUEST))
def test_moveit_bad_request(tmp_path, case):
    fn, field, phrase = MOVEIT_BAD_REQUEST[case]
    scene, req = _moveit_case(tmp_path, request_fn=fn)
    with pytest.raises(InputError) as ei:
        import_moveit(scene, req)
    assert ei.value.field == field and ei.value.source == str(req)
    assert f"{req}: {field}: " in str(ei.value) and phrase in str(ei.value)


def test_moveit_start_from_scene_robot_state(tmp_path):
    def drop_start(r):
        r.pop("start_state")

    scene, req = _moveit_case(tmp_path, request_fn=drop_start)
    # the example scene's robot state is all zeros: joint 4 = 0 is outside [-3.0718, -0.0698]
    with pytest.raises(InputError) as ei:
        import_moveit(scene, req)
    assert ei.value.source == str(scene) and ei.value.field == "robot_state.joint_state.position[3]"

    def good_state(s):
        s["robot_state"]["joint_state"]["position"] = [0.1, -0.5, 0, -2.0, 0, 1.5, 0.7, 0.04, 0.04]

    scene, req = _moveit_case(tmp_path, scene_fn=good_state, request_fn=drop_start)
    p = import_moveit(scene, req)
    assert p.start == (0.1, -0.5, 0.0, -2.0, 0.0, 1.5, 0.7)
    assert p.extras["moveit"]["start_from"] == "scene robot_state"


def test_moveit_file_errors(tmp_path):
    with pytest.raises(InputError, match=r"nope\.yaml: YAML file not found"):
        import_moveit(tmp_path / "nope.yaml", REQUEST)
    bad = HERE.parents[1] / "fixtures" / "bad" / "bad_syntax.yaml"
    with pytest.raises(InputError, match=r"bad_syntax\.yaml: not valid YAML"):
        import_moveit(SCENE, bad)


# ----------------------------------------------------------------------------- many files


def test_import_problem_files_bad_format():
    with pytest.raises(InputError, match="unknown import format 'urdf'"):
        import_problem_files([str(ROBOMETRICS)], "urdf")


def test_import_moveit_pairs_and_folder(tmp_path):
    ps = import_problem_files([str(SCENE), str(REQUEST)], "moveit")
    assert len(ps) == 1 and ps[0] == import_moveit(SCENE, REQUEST)
    with pytest.raises(InputError, match="must be followed by its request file"):
        import_problem_files([str(SCENE), str(REQUEST), str(SCENE)], "moveit")

    folder = tmp_path / "mbm_shelf"
    folder.mkdir()
    for k in ("0001", "0002"):
        (folder / f"scene{k}.yaml").write_bytes(SCENE.read_bytes())
        (folder / f"request{k}.yaml").write_bytes(REQUEST.read_bytes())
    (folder / "scene_sensed0001.yaml").write_text("not: [a scene", encoding="utf-8")  # ignored
    ps = import_problem_files([str(folder)], "moveit")
    assert [p.id for p in ps] == ["mbm_shelf-0001", "mbm_shelf-0002"]
    assert {p.env for p in ps} == {"external/mbm_shelf"}
    save_problems(ps, tmp_path / "mbm.json")
    assert load_problems(tmp_path / "mbm.json").problems == ps.problems

    (folder / "scene0003.yaml").write_bytes(SCENE.read_bytes())
    with pytest.raises(InputError, match="scene0003.yaml has no matching request0003.yaml"):
        import_problem_files([str(folder)], "moveit")


def test_import_robometrics_files_and_duplicates(tmp_path):
    doc = _yaml(ROBOMETRICS)
    other = _dump(tmp_path / "other.yaml", {"cubby_panda": copy.deepcopy(doc[SET][:2])})
    ps = import_problem_files([str(ROBOMETRICS), str(other)], "robometrics")
    assert len(ps) == 7 and ps[5].id == "cubby_panda-0000" and ps[5].env == "external/cubby_panda"
    with pytest.raises(InputError, match=r"duplicate problem id 'bookshelf_small_panda-0000'"):
        import_problem_files([str(ROBOMETRICS), str(ROBOMETRICS)], "robometrics")


# ----------------------------------------------------------------------------- validity (the robot's stand)


def _with_obstacles(p, obstacles):
    import dataclasses

    from elmp.types import Scene

    return dataclasses.replace(p, scene=Scene(tuple(obstacles)), extras={})


def test_robometrics_stand_touches_the_base_but_problems_are_valid(robometrics, robot, checker, model):
    """cube_robot_stand is the mount under panda_link0 (its top face is the base's z = 0 plane): the
    base's geometry reaches it, but the fixed base is left out of env checks, so every imported
    problem is valid at its start and goal for the mesh checker and at its start for the planners."""
    from elmp.geometry.sdf import pack_scenes
    from elmp.problems.importers import check_imported
    from elmp.robot.sphere_checker import SphereChecker

    assert robot.static_links == ("panda_link0",)
    p0 = robometrics[0]
    stand = next(o for o in p0.scene.obstacles if o.name == "cube_robot_stand")
    assert stand.center[2] + stand.half_extents[2] == pytest.approx(0.0, abs=1e-12)
    base = model.spheres.spheres_of("panda_link0")  # link0's frame is the world frame
    assert (base[:, 2] - base[:, 3]).min() < -0.01  # its spheres dip into the stand
    # the torch model reports the base as infinitely far from the scene, every other sphere as usual
    f = model.frames(torch.as_tensor(np.asarray([p0.start])))
    d = model.env_distance(f, pack_scenes([p0.scene], torch.float64))[0].numpy()
    static = model.spheres.static_mask(robot)
    assert static.sum() == len(base) and (d[static] > 1e3).all() and (d[~static] < 10).all()
    checks = check_imported(robometrics, record=False)
    assert [c.valid for c in checks] == [True] * 5 and {c.reason for c in checks} == {"ok"}
    assert all(c.planner_start for c in checks)
    assert checks[0].planner_goal and checks[2].planner_goal  # the sphere model is stricter at some goals
    for p in robometrics:
        assert checker.check(p.start, p.scene, p.tool).free
        assert checker.check(p.goal_configuration, p.scene, p.tool).free
        assert SphereChecker(p.scene, p.tool).valid(p.start)
    assert "import_check" not in p0.extras  # record=False


def test_colliding_start_is_still_rejected(robometrics, robot):
    """A box around the elbow at the start configuration is an env collision for both checkers."""
    from elmp.problems.importers import check_imported
    from elmp.robot.sphere_checker import SphereChecker

    p = robometrics[0]
    T4 = _fk(p.start, "panda_link4")[0]
    elbow = Box(tuple(T4[:3, 3]), (1.0, 0.0, 0.0, 0.0), (0.05, 0.05, 0.05), "elbow_box")
    bad = _with_obstacles(p, p.scene.obstacles + (elbow,))
    (c,) = check_imported([bad])
    assert not c.valid and c.reason == "start_env_collision" and c.start == "env_collision"
    assert any(o == "elbow_box" for _, o in c.start_pairs)
    assert not c.planner_start and not SphereChecker(bad.scene, bad.tool).valid(bad.start)
    assert bad.extras["import_check"]["reason"] == "start_env_collision"
    assert bad.extras["import_check"]["valid"] is False


def test_the_stand_still_counts_for_moving_links(robometrics, checker):
    """Only the fixed base is exempt: a stand raised into the arm collides with the moving links."""
    from elmp.problems.importers import check_imported
    from elmp.robot.sphere_checker import SphereChecker

    p = robometrics[0]
    raised = Box((-0.05, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.15, 0.125, 0.4), "cube_robot_stand")
    bad = _with_obstacles(p, [o for o in p.scene.obstacles if o.name != "cube_robot_stand"] + [raised])
    rep = checker.check(bad.start, bad.scene, bad.tool)
    bodies = {b for b, _ in rep.env_pairs}
    assert rep.env and "panda_link0" not in bodies and bodies & {"panda_link1", "panda_link2"}
    assert not SphereChecker(bad.scene, bad.tool).valid(bad.start)
    assert check_imported([bad], record=False)[0].reason == "start_env_collision"


def test_goal_collision_and_missing_goal(robometrics):
    """A box at the goal's hand rejects the problem as goal_env_collision; no goal configuration
    is not a rejection."""
    import dataclasses

    from elmp.problems.importers import check_imported, summarize_checks

    p = robometrics[0]
    Th = _fk(p.goal_configuration, "panda_hand")[0]
    at_goal = Box(tuple(Th[:3, 3]), (1.0, 0.0, 0.0, 0.0), (0.03, 0.03, 0.03), "goal_box")
    bad = _with_obstacles(p, p.scene.obstacles + (at_goal,))
    no_goal = dataclasses.replace(p, goal_configuration=None, extras={})
    checks = check_imported([p, bad, no_goal], record=False)
    assert [c.reason for c in checks] == ["ok", "goal_env_collision", "ok"]
    assert checks[1].start == "ok" and checks[1].planner_goal is False
    assert checks[2].goal == "no_goal_configuration" and checks[2].planner_goal is None and checks[2].valid
    s = summarize_checks(checks)
    assert s["n"] == 3 and s["valid"] == 2 and s["rejected"] == 1 and s["reasons"] == {"goal_env_collision": 1}
    assert s["planner_start_valid"] == 3 and s["planner_goal_valid"] == 1 and s["planner_valid"] == 2


@pytest.mark.parametrize("margin", [-0.01, float("nan"), "x"])
def test_check_imported_bad_margin(robometrics, margin):
    from elmp.problems.importers import check_imported

    with pytest.raises(InputError) as e:
        check_imported(robometrics[:1], planner_margin=margin)
    assert e.value.field == "planner_margin"


def test_cli_import_reports_validity(tmp_path, capsys):
    from elmp.cli import main

    out = tmp_path / "rm.json"
    assert main(["import-problems", str(ROBOMETRICS), "--format", "robometrics", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "5/5 valid at start and goal; rejected: none" in text and "start valid 5/5" in text
    loaded = load_problems(out).problems
    assert all(p.extras["import_check"]["valid"] for p in loaded)
    assert main(["import-problems", str(ROBOMETRICS), "--format", "robometrics", "--out", str(out), "--no-check"]) == 0
    assert "mesh checker" not in capsys.readouterr().out
    assert all("import_check" not in p.extras for p in load_problems(out).problems)


def _alias_bomb(levels: int = 9) -> str:
    """'Billion laughs': each level lists the previous one nine times (9^levels leaves)."""
    lines = ['a0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for i in range(1, levels):
        lines.append(f"a{i}: &a{i} [" + ",".join([f"*a{i - 1}"] * 9) + "]")
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("fmt", ["robometrics", "moveit"])
def test_yaml_aliases_are_refused_before_anything_expands(tmp_path, fmt, capsys):
    from elmp.cli import main

    bomb = tmp_path / "bomb.yaml"
    bomb.write_text(_alias_bomb(), encoding="utf-8")  # 9^9 = 387 M leaves if expanded
    paths = [str(bomb)] if fmt == "robometrics" else [str(bomb), str(REQUEST)]
    with pytest.raises(InputError, match="anchors and aliases"):
        import_problem_files(paths, fmt)
    out = tmp_path / "out.json"
    assert main(["import-problems", *paths, "--format", fmt, "--out", str(out)]) == 2
    assert "anchors and aliases" in capsys.readouterr().err and not out.exists()


def test_moveit_attached_tool_in_the_tcp_frame(capsys, tmp_path):
    """robot_state.attached_collision_objects on panda_hand becomes the problem's tool, moved
    from the hand frame into the TCP frame (hand + 0.1034 m on z); what elmp cannot honour
    (touch_links other than its own set) is a warning, never silent."""
    from elmp.cli import main

    p = import_moveit(ATTACHED, REQUEST)
    assert p.tool is not None and p.tool.name == "screwdriver"
    cyl, box = p.tool.primitives
    assert isinstance(cyl, Cylinder) and np.allclose(cyl.center, 0, atol=1e-9) and cyl.radius == 0.014
    assert isinstance(box, Box) and np.allclose(box.center, [0, 0, 0.065], atol=1e-9)
    assert np.allclose(box.half_extents, [0.004, 0.004, 0.03])
    assert any("touch_links" in w for w in p.extras["import_warnings"])
    out = str(tmp_path / "a.json")
    assert main(["import-problems", str(ATTACHED), str(REQUEST), "--format", "moveit", "--out", out, "--no-check"]) == 0
    assert "warning:" in capsys.readouterr().err
    assert load_problems(tmp_path / "a.json").problems[0].tool.name == "screwdriver"


def test_moveit_meshes_and_objects_on_other_links(tmp_path):
    scene = _yaml(ATTACHED)
    cube = [{"x": x, "y": y, "z": z} for x in (0, 0.1) for y in (0, 0.2) for z in (0, 0.04)]
    scene["world"]["collision_objects"].append({"id": "crate", "meshes": [{"vertices": cube, "triangles": []}],
                                                "mesh_poses": [{"position": [0.5, 0.0, 0.3]}]})  # fmt: skip
    scene["robot_state"]["attached_collision_objects"].append(
        {"link_name": "panda_link5", "object": {"id": "cable", "primitives": [{"type": "sphere", "dimensions": [0.02]}],
                                                "primitive_poses": [{"position": [0, 0, 0]}]}})  # fmt: skip
    p = import_moveit(_dump(tmp_path / "s.yaml", scene), REQUEST)
    crate = next(o for o in p.scene.obstacles if o.name == "crate")
    assert isinstance(crate, Box) and np.allclose(sorted(crate.half_extents), [0.02, 0.05, 0.1], atol=1e-6)
    assert np.allclose(crate.center, [0.55, 0.1, 0.32], atol=1e-6)
    w = p.extras["import_warnings"]
    assert any("crate" in x and "bounding box" in x for x in w)
    assert any("cable" in x and "panda_link5" in x and "ignored" in x for x in w)
    assert p.tool.name == "screwdriver"  # the object on link5 is not part of the tool


# ----------------------------------------------------------------------------- pose goals, .scene, scaling


def test_moveit_pose_goal_is_the_tcp_pose_of_the_joint_goal(moveit):
    p = import_moveit(ATTACHED, POSE_REQUEST)
    j = import_moveit(ATTACHED, REQUEST)
    # the pose example is the FK of the joint example's goal, printed to 6 decimals
    np.testing.assert_allclose(p.target.position, j.target.position, atol=2e-6)
    assert rotation_angle_between_np(_R(p.target), _R(j.target)) < 1e-5
    assert p.goal_configuration is None and p.tool is not None
    asked = p.extras["moveit"]["pose_goal"]
    assert asked["link"] == "panda_hand" and asked["position_tolerance_m"] == 0.001
    assert p.extras["velocity_scale"] == 0.5 and p.extras["acceleration_scale"] == 0.5


def test_moveit_pose_goal_offset_and_links(tmp_path):
    req = _yaml(POSE_REQUEST)
    T_hand = _fk([-0.42, 0.31, -0.12, -2.05, 0.08, 2.33, 0.41], "panda_hand")[0]
    gc = req["goal_constraints"][0]
    pc, oc = gc["position_constraints"][0], gc["orientation_constraints"][0]
    # the point 0.1034 m along the hand's z (the TCP) held at the region's centre: the same TCP target
    pc["target_point_offset"] = {"x": 0.0, "y": 0.0, "z": PANDA_TCP_OFFSET}
    tcp = T_hand[:3, 3] + T_hand[:3, 2] * PANDA_TCP_OFFSET
    pc["constraint_region"]["primitive_poses"][0]["position"] = dict(zip("xyz", map(float, tcp)))
    p = import_moveit(ATTACHED, _dump(tmp_path / "r.yaml", req))
    np.testing.assert_allclose(p.target.position, tcp, atol=1e-9)
    pc["target_point_offset"] = {"x": 0.0, "y": 0.0, "z": 0.0}  # the hand's origin there: the TCP 0.1034 m further
    p = import_moveit(ATTACHED, _dump(tmp_path / "r.yaml", req))
    # (the request's quaternion has 6 decimals)
    np.testing.assert_allclose(p.target.position, tcp + T_hand[:3, 2] * PANDA_TCP_OFFSET, atol=1e-6)
    for link, phrase in (("panda_link4", "does not move rigidly"), ("gripper", "unknown link")):
        bad = copy.deepcopy(req)
        bad["goal_constraints"][0]["position_constraints"][0]["link_name"] = link
        bad["goal_constraints"][0]["orientation_constraints"][0]["link_name"] = link
        with pytest.raises(InputError, match=phrase) as e:
            import_moveit(ATTACHED, _dump(tmp_path / "b.yaml", bad))
        assert e.value.field == "goal_constraints[0].position_constraints[0].link_name"
    oc["link_name"] = "panda_link8"
    with pytest.raises(InputError, match="constrain one link"):
        import_moveit(ATTACHED, _dump(tmp_path / "c.yaml", req))


def test_moveit_scaling_factors(tmp_path):
    req = _yaml(POSE_REQUEST)
    req["max_velocity_scaling_factor"] = 0.0  # MoveIt's "unset"
    del req["max_acceleration_scaling_factor"]
    p = import_moveit(ATTACHED, _dump(tmp_path / "r.yaml", req))
    assert "velocity_scale" not in p.extras and "acceleration_scale" not in p.extras
    req["max_velocity_scaling_factor"] = 1.5
    with pytest.raises(InputError) as e:
        import_moveit(ATTACHED, _dump(tmp_path / "r.yaml", req))
    assert e.value.field == "max_velocity_scaling_factor"


def test_moveit_object_added_twice_is_refused_but_append_is_not(tmp_path):
    scene = _yaml(SCENE)
    objs = scene["world"]["collision_objects"]
    objs.append(copy.deepcopy(objs[0]))
    with pytest.raises(InputError, match="added twice") as e:
        import_moveit(_dump(tmp_path / "s.yaml", scene), REQUEST)
    assert e.value.field == f"world.collision_objects[{len(objs) - 1}].id"
    objs[-1]["operation"] = "APPEND"
    assert len(import_moveit(_dump(tmp_path / "s.yaml", scene), REQUEST).scene.obstacles) == len(objs)


SCENE_TEXT = """tabletop
* table
0.65 0 0.05
0 0 0 1
1
box
0.8 1.2 0.05
0 0 0
0 0 0 1
0.5 0.5 0.5 1
0
* post
0 0 0
0 0 0 1
1
cylinder
0.04 0.3
0.55 0.25 0.225
0 0 0.0998 0.9950
0 0 0 0
0
.
"""


def test_rviz_scene_text_files_in_both_formats(tmp_path):
    from elmp.problems.importers import parse_scene_text

    (tmp_path / "s.scene").write_text(SCENE_TEXT)
    p = import_moveit(tmp_path / "s.scene", REQUEST)
    table, post = p.scene.obstacles
    assert isinstance(table, Box) and isinstance(post, Cylinder)
    np.testing.assert_allclose(table.center, (0.65, 0.0, 0.05)) and np.testing.assert_allclose(
        table.half_extents, (0.4, 0.6, 0.025)
    )
    assert post.radius == 0.04 and post.height == 0.3
    # the older format: no object pose, no subframes; shape poses are in the world
    old = "tabletop\n* table\n1\nbox\n0.8 1.2 0.05\n0.65 0 0.05\n0 0 0 1\n0 0 0 0\n.\n"
    d = parse_scene_text(old)
    assert d["world"]["collision_objects"][0]["primitive_poses"][0]["position"] == [0.65, 0.0, 0.05]
    for text, line in (
        (SCENE_TEXT.replace("0.04 0.3", "0.04 0.3 9"), "line 17"),
        (SCENE_TEXT.replace("\n.\n", "\n"), None),
        (SCENE_TEXT.replace("cylinder", "torus"), "line 16"),
    ):
        (tmp_path / "b.scene").write_text(text)
        with pytest.raises(InputError) as e:
            import_moveit(tmp_path / "b.scene", REQUEST)
        assert e.value.source == str(tmp_path / "b.scene")
        if line:
            assert e.value.field == line
    (tmp_path / "y.yaml").write_text(SCENE_TEXT)  # the text format under a YAML name: named, not "got str"
    with pytest.raises(InputError, match="must end in .scene"):
        import_moveit(tmp_path / "y.yaml", REQUEST)


@pytest.mark.parametrize("key, value", [("name", True), ("position", "0.1 0.2")])
def test_a_start_state_of_the_wrong_shape_is_refused_naming_it(tmp_path, key, value):
    req = _yaml(REQUEST)
    req["start_state"]["joint_state"][key] = value
    with pytest.raises(InputError, match=rf"start_state\.joint_state\.{key}"):
        import_moveit(ATTACHED, _dump(tmp_path / "q.yaml", req))
