"""Problem-set files: round trip, the INTERFACES.md example, every validation error, atomic save."""

from __future__ import annotations

import copy
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

import elmp.tools
from elmp.errors import InputError
from elmp.geometry.primitives import Box, Cylinder, Sphere
from elmp.problems.io import (
    ENV_NAMES,
    FORMAT,
    ProblemSet,
    load_problems,
    problems_from_dict,
    problems_to_dict,
    save_problems,
)
from elmp.tools.tool import Tool
from elmp.types import Pose, Problem, Scene

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
EXAMPLE = FIXTURES / "interfaces_example.json"


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return tuple((v / np.linalg.norm(v)).tolist())


def _example() -> dict:
    return json.loads(EXAMPLE.read_text(encoding="utf-8"))


def _hand_made_set() -> ProblemSet:
    tool = Tool(
        name="wrench-3",
        primitives=(
            Box((0.0, 0.0, 0.12), (1.0, 0.0, 0.0, 0.0), (0.01, 0.015, 0.09), "shaft"),
            Cylinder((0.0, 0.0, 0.22), _unit([0.9, 0.1, -0.2, 0.3]), 0.02, 0.01, "head"),
        ),
        family="wrench",
        params={"length": 0.18, "head": "open"},
        extras={"mass_kg": 0.31, "vendor": {"sku": "W-3"}},
    )
    scene_a = Scene(
        (
            Box((0.8, 0.0, 0.2), (1.0, 0.0, 0.0, 0.0), (0.5, 0.7, 0.02), "table"),
            Cylinder((0.6, 0.2, 0.3), _unit([0.3, -0.2, 0.7, 0.1]), 0.04, 0.15, "can"),
            Sphere((0.5, -0.3, 0.4), (1.0, 0.0, 0.0, 0.0), 0.05, "ball"),
        ),
        extras={"seed": 17, "generator": {"name": "tabletop", "version": 2}},
    )
    p1 = Problem(
        id="tabletop-000001",
        env="tabletop",
        scene=scene_a,
        tool=tool,
        start=(-0.018, -0.76, 0.02, -2.342, 0.03, 1.541, 0.753),
        target=Pose((0.55, 0.1, 0.35), (0.0, 1.0, 0.0, 0.0)),
        goal_configuration=(0.1, 0.2, -0.1, -2.0, 0.05, 2.2, 0.8),
        extras={"difficulty": 0.7, "tags": ["a", "b"], "note": "ünïcode ok"},
    )
    p2 = Problem(
        id="cubby-000002",
        env="cubby",
        scene=Scene((Box((0.6, -0.2, 0.5), _unit([0.2, 0.1, 0.0, 0.97]), (0.2, 0.15, 0.01), "shelf"),)),
        tool=None,
        start=(0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785),
        target=Pose((0.6, -0.2, 0.6), _unit([0.1, 0.9, 0.3, -0.2])),
        hard=True,
    )
    p3 = Problem(
        id="ext-3",
        env="external/somewhere",
        scene=Scene((Sphere((0.4, 0.4, 0.4), (1.0, 0.0, 0.0, 0.0), 0.1, "s"),), extras={"x": None}),
        tool=Tool("ball-on-stick", (Sphere((0.0, 0.0, 0.1), (1.0, 0.0, 0.0, 0.0), 0.03),)),
        start=(0.5, 0.1, -0.3, -1.5, 0.2, 1.9, -0.4),
        target=Pose((0.3, 0.5, 0.25), _unit([0.7, 0.7, 0.1, 0.05])),
        extras={"source": {"format": "hand"}},
    )
    return ProblemSet([p1, p2, p3], "panda", extras={"description": "hand made", "created_by": {"who": "test"}})


# ----------------------------------------------------------------------------- round trip


def test_round_trip_hand_made_set(tmp_path):
    ps = _hand_made_set()
    path = tmp_path / "set.json"
    save_problems(ps, path)
    loaded = load_problems(path)
    assert loaded.problems == ps.problems
    assert loaded == ps  # robot and top-level extras too
    # extras are compare=False in the dataclasses: compare the full documents as well
    assert problems_to_dict(loaded) == problems_to_dict(ps)
    assert loaded[0].extras == {"difficulty": 0.7, "tags": ["a", "b"], "note": "ünïcode ok"}
    assert loaded[0].scene.extras == {"seed": 17, "generator": {"name": "tabletop", "version": 2}}
    assert loaded[0].tool.extras == {"mass_kg": 0.31, "vendor": {"sku": "W-3"}}
    assert loaded[0].tool.params == {"length": 0.18, "head": "open"}
    assert loaded[1].tool is None and loaded[1].hard is True
    assert loaded.extras == {"description": "hand made", "created_by": {"who": "test"}}
    # a second round is byte-identical
    save_problems(loaded, tmp_path / "again.json")
    assert (tmp_path / "again.json").read_bytes() == path.read_bytes()


def test_saved_file_matches_interfaces_structure(tmp_path):
    path = tmp_path / "set.json"
    save_problems(_hand_made_set(), path)
    doc = json.loads(path.read_text(encoding="utf-8"))
    ex = _example()
    assert doc["format"] == FORMAT == ex["format"]
    assert doc["robot"] == "panda"
    assert list(doc)[:2] == ["format", "robot"] and list(doc)[-1] == "problems"
    assert set(ex) <= set(doc)
    ex_p = ex["problems"][0]
    ex_obs = {o["type"]: set(o) for o in ex_p["scene"]["obstacles"]}
    for p in doc["problems"]:
        assert set(ex_p) <= set(p)
        for o in p["scene"]["obstacles"]:
            assert set(o) == ex_obs[o["type"]]
        if p["tool"] is not None:
            assert set(ex_p["tool"]) <= set(p["tool"])
            for prim in p["tool"]["primitives"]:
                assert ex_obs[prim["type"]] - {"name"} <= set(prim)
        assert set(p["target"]) == {"position", "quaternion"}
        assert len(p["start"]) == 7
    assert doc["problems"][1]["tool"] is None
    assert doc["problems"][0]["goal_configuration"] == [0.1, 0.2, -0.1, -2.0, 0.05, 2.2, 0.8]
    assert "goal_configuration" not in doc["problems"][1]


def test_interfaces_example_loads():
    ps = load_problems(EXAMPLE)
    assert ps.robot == "panda" and len(ps) == 1
    p = ps[0]
    assert p.id == "tabletop-000017" and p.env == "tabletop" and p.hard is False
    assert [o.type for o in p.scene.obstacles] == ["box", "cylinder", "sphere"]
    box, cyl, sph = p.scene.obstacles
    assert box.half_extents == (0.5, 0.7, 0.02) and box.name == "table"
    assert (cyl.radius, cyl.height) == (0.04, 0.15)
    assert sph.radius == 0.05 and sph.center == (0.5, -0.3, 0.4)
    assert p.tool.name == "wrench-3" and p.tool.primitives[0].half_extents == (0.01, 0.015, 0.09)
    assert p.start == (-0.018, -0.76, 0.02, -2.342, 0.03, 1.541, 0.753)
    assert p.target == Pose((0.55, 0.1, 0.35), (0.0, 1.0, 0.0, 0.0))
    assert p.goal_configuration is None


def test_unknown_keys_in_file_survive(tmp_path):
    d = _example()
    d["my_top"] = {"k": [1, 2, 3]}
    d["problems"][0]["my_problem"] = "p"
    d["problems"][0]["scene"]["my_scene"] = 1.5
    d["problems"][0]["tool"]["my_tool"] = True
    src = tmp_path / "in.json"
    src.write_text(json.dumps(d), encoding="utf-8")
    out = tmp_path / "out.json"
    save_problems(load_problems(src), out)
    doc = json.loads(out.read_text(encoding="utf-8"))
    assert doc["my_top"] == {"k": [1, 2, 3]}
    assert doc["problems"][0]["my_problem"] == "p"
    assert doc["problems"][0]["scene"]["my_scene"] == 1.5
    assert doc["problems"][0]["tool"]["my_tool"] is True
    assert load_problems(out) == load_problems(src)


def test_save_accepts_a_list_and_external_envs(tmp_path):
    ps = _hand_made_set()
    save_problems(ps.problems[1:], tmp_path / "l.json")
    loaded = load_problems(tmp_path / "l.json")
    assert loaded.problems == ps.problems[1:] and loaded.robot == "panda" and loaded.extras == {}
    assert {"tabletop", "cubby", "dresser", "cabinet", "bin", "external"} == set(ENV_NAMES)


def test_non_normalised_quaternion_is_normalised_and_then_stable(tmp_path):
    d = _example()
    d["problems"][0]["target"]["quaternion"] = [0.0, 1.0005, 0.0, 0.0]  # within the 1e-3 tolerance
    ps = problems_from_dict(d)
    assert ps[0].target.quaternion == (0.0, 1.0, 0.0, 0.0)
    save_problems(ps, tmp_path / "a.json")
    assert load_problems(tmp_path / "a.json") == ps


# ----------------------------------------------------------------------------- bad input


def _mutate(fn):
    d = _example()
    fn(d)
    return d


def _set(path, value):
    def f(d):
        obj = d
        for k in path[:-1]:
            obj = obj[k]
        obj[path[-1]] = value

    return f


def _delete(path):
    def f(d):
        obj = d
        for k in path[:-1]:
            obj = obj[k]
        del obj[path[-1]]

    return f


def _duplicate_problem(d):
    d["problems"].append(copy.deepcopy(d["problems"][0]))


BAD_DICTS = {
    # case: (mutation, exact field, a phrase of the message)
    "missing_format": (_delete(["format"]), "format", "missing required field"),
    "wrong_format": (_set(["format"], "elmp.problems/2"), "format", "unsupported format"),
    "unknown_robot": (_set(["robot"], "ur5"), "robot", "unknown robot"),
    "problems_not_list": (_set(["problems"], {"a": 1}), "problems", "expected a list"),
    "problems_missing": (_delete(["problems"]), "problems", "missing required field"),
    "duplicate_ids": (_duplicate_problem, "problems[1].id", "duplicate problem id 'tabletop-000017'"),
    "missing_start": (_delete(["problems", 0, "start"]), "problems[0].start", "missing required field"),
    "missing_target_position": (
        _delete(["problems", 0, "target", "position"]),
        "problems[0].target.position",
        "missing",
    ),
    "missing_tool_key": (_delete(["problems", 0, "tool"]), "problems[0].tool", "missing required field"),
    "nan_start": (_set(["problems", 0, "start", 2], float("nan")), "problems[0].start[2]", "finite"),
    "inf_target": (
        _set(["problems", 0, "target", "position", 0], float("inf")),
        "problems[0].target.position[0]",
        "finite",
    ),
    "nan_obstacle": (
        _set(["problems", 0, "scene", "obstacles", 0, "half_extents", 1], float("nan")),
        "problems[0].scene.obstacles[0].half_extents[1]",
        "finite",
    ),
    "non_unit_quaternion": (
        _set(["problems", 0, "target", "quaternion"], [0.0, 1.2, 0.0, 0.0]),
        "problems[0].target.quaternion",
        "unit norm, got norm 1.2",
    ),
    "joint_out_of_limits": (_set(["problems", 0, "start", 3], 0.0), "problems[0].start[3]", "outside limits"),
    "goal_out_of_limits": (
        _set(["problems", 0, "goal_configuration"], [0, 0, 0, -1, 0, 3.9, 0]),
        "problems[0].goal_configuration[5]",
        "outside limits",
    ),
    "start_wrong_length": (
        _set(["problems", 0, "start"], [0.0] * 6),
        "problems[0].start",
        "expected 7 numbers",
    ),
    "start_not_numbers": (
        _set(["problems", 0, "start", 0], "zero"),
        "problems[0].start[0]",
        "expected a number",
    ),
    "bad_primitive_type": (
        _set(["problems", 0, "scene", "obstacles", 1, "type"], "cone"),
        "problems[0].scene.obstacles[1].type",
        "unknown primitive type",
    ),
    "negative_radius": (
        _set(["problems", 0, "scene", "obstacles", 2, "radius"], -0.05),
        "problems[0].scene.obstacles[2].radius",
        "must be positive",
    ),
    "half_extents_length": (
        _set(["problems", 0, "tool", "primitives", 0, "half_extents"], [0.01, 0.02]),
        "problems[0].tool.primitives[0].half_extents",
        "expected 3 numbers",
    ),
    "obstacles_not_list": (
        _set(["problems", 0, "scene", "obstacles"], "none"),
        "problems[0].scene.obstacles",
        "expected a list",
    ),
    "env_with_control_characters": (
        _set(["problems", 0, "env"], "kitchen\x1b[31m"),
        "problems[0].env",
        "printable characters",
    ),
    "empty_env": (_set(["problems", 0, "env"], ""), "problems[0].env", "non-empty string"),
    "target_not_a_pose": (
        _set(["problems", 0, "target"], {"pos": [0.5, 0.0, 0.5]}),
        "problems[0].target",
        '"position": [x, y, z], "quaternion": [w, x, y, z]',
    ),
    "target_matrix_not_rigid": (
        _set(["problems", 0, "target"], {"matrix": [[2, 0, 0, 0.5], [0, 1, 0, 0], [0, 0, 1, 0.5], [0, 0, 0, 1]]}),
        "problems[0].target.matrix",
        "not a rigid transform",
    ),
    "hard_not_bool": (_set(["problems", 0, "hard"], "yes"), "problems[0].hard", "true or false"),
    "problem_not_object": (_set(["problems", 0], [1, 2]), "problems[0]", "expected an object"),
}


@pytest.mark.parametrize("case", sorted(BAD_DICTS))
def test_bad_problem_file(tmp_path, case):
    mutate, field, phrase = BAD_DICTS[case]
    path = tmp_path / f"bad_{case}.json"
    path.write_text(json.dumps(_mutate(mutate)), encoding="utf-8")  # NaN / inf as JSON literals
    with pytest.raises(InputError) as ei:
        load_problems(path)
    e = ei.value
    assert e.field == field
    assert e.source == str(path)
    assert f"{path}: {field}: " in str(e)
    assert phrase in str(e)


def test_nan_literal_reaches_the_validator(tmp_path):
    text = EXAMPLE.read_text(encoding="utf-8").replace("[0.55, 0.1, 0.35]", "[0.55, NaN, 0.35]")
    assert "NaN" in text
    path = tmp_path / "nan.json"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(InputError, match=r"nan\.json: problems\[0\]\.target\.position\[1\]: must be finite"):
        load_problems(path)


def test_message_example_of_the_spec():
    d = _mutate(_set(["problems", 0, "target", "quaternion"], [1.2, 0.0, 0.0, 0.0]))
    d["problems"] = [copy.deepcopy(d["problems"][0]) for _ in range(4)]
    for i, p in enumerate(d["problems"]):
        p["id"] = f"p{i}"
        if i < 3:
            p["target"]["quaternion"] = [1, 0, 0, 0]
    with pytest.raises(InputError) as ei:
        problems_from_dict(d, source="my.json")
    assert str(ei.value) == (
        "my.json: problems[3].target.quaternion: quaternion (w, x, y, z) must have unit norm, got norm 1.2"
    )


def test_without_source_the_message_has_only_the_field():
    with pytest.raises(InputError) as ei:
        problems_from_dict(_mutate(_set(["problems", 0, "env"], "")))
    assert str(ei.value).startswith("problems[0].env: ")


def test_not_json_reports_line_and_column():
    path = FIXTURES / "bad" / "not_json.json"
    with pytest.raises(InputError) as ei:
        load_problems(path)
    assert str(ei.value).startswith(f"{path}: not valid JSON: ")
    assert "line 4, column 3" in str(ei.value)


def test_not_utf8_reports_the_position():
    path = FIXTURES / "bad" / "not_utf8.json"
    with pytest.raises(InputError) as ei:
        load_problems(path)
    assert str(ei.value).startswith(f"{path}: not UTF-8 text")
    assert "0xe9" in str(ei.value) and "line 4" in str(ei.value)


def test_missing_file_and_folder(tmp_path):
    with pytest.raises(InputError, match=r"nope\.json: problem-set file not found"):
        load_problems(tmp_path / "nope.json")
    with pytest.raises(InputError, match="got a folder"):
        load_problems(tmp_path)


def test_top_level_not_an_object(tmp_path):
    path = tmp_path / "list.json"
    path.write_text("[1, 2]", encoding="utf-8")
    with pytest.raises(InputError) as ei:
        load_problems(path)
    assert ei.value.field == "<root>" and str(path) in str(ei.value)


# ----------------------------------------------------------------------------- tool by name


def _fake_make_tool(name):
    if name != "wrench-3":
        raise KeyError(f"no tool family for {name!r}")
    return Tool(name, (Box((0.0, 0.0, 0.1), (1.0, 0.0, 0.0, 0.0), (0.01, 0.01, 0.05)),), family="wrench")


def test_tool_given_by_name(tmp_path, monkeypatch):
    monkeypatch.setattr(elmp.tools, "make_tool", _fake_make_tool, raising=False)
    path = tmp_path / "named.json"
    path.write_text(json.dumps(_mutate(_set(["problems", 0, "tool"], "wrench-3"))), encoding="utf-8")
    ps = load_problems(path)
    assert ps[0].tool == _fake_make_tool("wrench-3")
    save_problems(ps, tmp_path / "out.json")  # written back in full
    doc = json.loads((tmp_path / "out.json").read_text(encoding="utf-8"))
    assert doc["problems"][0]["tool"]["name"] == "wrench-3" and len(doc["problems"][0]["tool"]["primitives"]) == 1
    assert load_problems(tmp_path / "out.json") == ps


@pytest.mark.parametrize("name,phrase", [("spoon-9", "no tool family"), ("", "non-empty")])
def test_unknown_tool_name(tmp_path, monkeypatch, name, phrase):
    monkeypatch.setattr(elmp.tools, "make_tool", _fake_make_tool, raising=False)
    path = tmp_path / "badtool.json"
    path.write_text(json.dumps(_mutate(_set(["problems", 0, "tool"], name))), encoding="utf-8")
    with pytest.raises(InputError) as ei:
        load_problems(path)
    assert ei.value.field == "problems[0].tool"
    assert f"{path}: problems[0].tool: " in str(ei.value) and phrase in str(ei.value)


# ----------------------------------------------------------------------------- atomic save


def _old_file(tmp_path) -> tuple[Path, bytes]:
    path = tmp_path / "set.json"
    save_problems(load_problems(EXAMPLE), path)
    return path, path.read_bytes()


def test_atomic_save_when_writing_fails(tmp_path, monkeypatch):
    path, before = _old_file(tmp_path)

    def broken_dump(obj, f, **kw):
        f.write('{"format": "elmp.prob')  # half a document, then the crash
        f.flush()
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(json, "dump", broken_dump)
    with pytest.raises(RuntimeError, match="disk on fire"):
        save_problems(_hand_made_set(), path)
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["set.json"]


def test_atomic_save_when_replace_fails(tmp_path, monkeypatch):
    path, before = _old_file(tmp_path)

    def broken_replace(src, dst):
        raise OSError("rename failed")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError, match="rename failed"):
        save_problems(_hand_made_set(), path)
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["set.json"]


def test_failed_save_of_a_new_file_leaves_nothing(tmp_path, monkeypatch):
    monkeypatch.setattr(os, "replace", lambda a, b: (_ for _ in ()).throw(OSError("no")))
    with pytest.raises(OSError):
        save_problems(_hand_made_set(), tmp_path / "new.json")
    assert os.listdir(tmp_path) == []


def test_save_refuses_invalid_sets_and_keeps_old_file(tmp_path):
    path, before = _old_file(tmp_path)
    ps = _hand_made_set()
    dup = ProblemSet(ps.problems + [ps.problems[0]])
    with pytest.raises(InputError, match=r"problems\[3\]\.id: duplicate problem id"):
        save_problems(dup, path)
    nan_extra = ProblemSet(ps.problems, extras={"bad": math.nan})
    with pytest.raises(InputError, match="cannot write as JSON"):
        save_problems(nan_extra, path)
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["set.json"]


def test_saved_file_has_normal_permissions(tmp_path):
    path = tmp_path / "perm.json"
    save_problems(_hand_made_set(), path)
    mask = os.umask(0)
    os.umask(mask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~mask
    os.chmod(path, 0o640)
    save_problems(_hand_made_set(), path)  # an existing file keeps its mode
    assert path.stat().st_mode & 0o777 == 0o640


def test_tool_by_name_with_the_real_generator(tmp_path):
    expected = elmp.tools.make_tool("wrench-3")
    path = tmp_path / "real.json"
    path.write_text(json.dumps(_mutate(_set(["problems", 0, "tool"], "wrench-3"))), encoding="utf-8")
    ps = load_problems(path)
    assert ps[0].tool == expected
    save_problems(ps, tmp_path / "out.json")
    assert load_problems(tmp_path / "out.json") == ps
    bad = tmp_path / "unknown.json"
    bad.write_text(json.dumps(_mutate(_set(["problems", 0, "tool"], "spoon-x"))), encoding="utf-8")
    with pytest.raises(InputError) as ei:
        load_problems(bad)
    assert ei.value.field == "problems[0].tool" and str(ei.value).startswith(f"{bad}: problems[0].tool: ")


def test_save_fsyncs_the_temp_file_before_replacing(tmp_path, monkeypatch):
    events = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        events.append(("fsync", os.path.realpath(f"/proc/self/fd/{fd}") if os.path.exists("/proc/self/fd") else fd))
        real_fsync(fd)

    def replace(src, dst):
        events.append(("replace", os.path.realpath(src)))
        real_replace(src, dst)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    save_problems(_hand_made_set(), tmp_path / "s.json")
    kinds = [k for k, _ in events]
    assert "replace" in kinds and "fsync" in kinds[: kinds.index("replace")]
    tmp_name = events[kinds.index("replace")][1]
    assert Path(tmp_name).parent == tmp_path.resolve()  # the temp file lives in the target's folder
    if os.path.exists("/proc/self/fd"):
        assert ("fsync", tmp_name) in events[: kinds.index("replace")]


def test_any_env_tag_a_matrix_target_and_near_miss_keys(tmp_path):
    """A problem's env is a tag (any name groups metrics); a target may be a 4x4 matrix; an unknown
    key one letter from a known one is kept and warned of, naming the closest key."""
    import warnings

    import numpy as np

    from elmp.types import InputWarning, Pose

    doc = json.loads(EXAMPLE.read_text(encoding="utf-8"))
    p0 = doc["problems"][0]
    T = Pose.from_dict(p0["target"]).matrix
    doc["problems"][0] = {**p0, "env": "my-lab/bench 3", "target": {"matrix": T.tolist()}, "goal_configuraton": [0] * 7}
    path = tmp_path / "p.json"
    path.write_text(json.dumps(doc), encoding="utf-8")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        [p] = load_problems(path).problems[:1]
    assert p.env == "my-lab/bench 3"
    np.testing.assert_allclose(p.target.matrix, T, atol=1e-12)
    msgs = [str(w.message) for w in caught if issubclass(w.category, InputWarning)]
    assert any("'goal_configuraton'" in m and "did you mean 'goal_configuration'" in m for m in msgs)
    assert p.extras["goal_configuraton"] == [0] * 7  # kept
    save_problems([p], tmp_path / "out.json")  # a custom tag saves (the API's make_problem builds "custom")
    assert load_problems(tmp_path / "out.json").problems[0].env == "my-lab/bench 3"


def test_one_problem_of_a_file_alone(tmp_path):
    """load_problems(only=i): the very problem the whole file's load gives, without parsing the
    others (a broken one elsewhere is not read); a duplicate of its id and a position out of
    range are errors naming the field."""
    from elmp.problems.sampling import sample_problems

    ps = sample_problems("cubby", 3, seed=4)
    path = tmp_path / "p.json"
    save_problems(ps, path)
    full = load_problems(path)
    for i in range(3):
        one = load_problems(path, only=i)
        assert len(one.problems) == 1 and one.robot == full.robot
        assert one.problems[0].to_dict() == full.problems[i].to_dict()
    d = json.loads(path.read_text())
    d["problems"][2]["start"] = "broken"
    path.write_text(json.dumps(d))
    assert load_problems(path, only=0).problems[0].id == full.problems[0].id
    with pytest.raises(InputError, match="start"):
        load_problems(path, only=2)
    with pytest.raises(InputError, match="out of range") as e:
        load_problems(path, only=3)
    assert e.value.field == "index"
    d["problems"][2] = dict(d["problems"][0])
    path.write_text(json.dumps(d))
    with pytest.raises(InputError, match="duplicate problem id") as e:
        load_problems(path, only=0)
    assert e.value.field == "problems[2].id"
    assert load_problems(path, only=1).problems[0].id == full.problems[1].id  # (not its business)
