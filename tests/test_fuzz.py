"""Fuzzing every loader of user files (Hypothesis): problem files, trajectory files, robometrics and
MoveIt YAML, checkpoints, HDF5 expert files, point clouds (.npy / .ply / .pcd) — random structure,
random numbers (NaN, huge, negative), random truncation and flipped bytes. Property: a valid
value, or an InputError naming the field / file (the CLI's exit 2 and one line); never another
exception, never an output much larger than the input, and never more memory at the peak
(tracemalloc, numpy included) than a bounded multiple of the input's size. CI runs a bounded
number of examples; ``ELMP_FUZZ_EXAMPLES=2000 pytest tests/test_fuzz.py`` runs longer."""

from __future__ import annotations

import copy
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from elmp.errors import InputError

FIXTURES = Path(__file__).parent / "fixtures"
EXAMPLES = int(os.environ.get("ELMP_FUZZ_EXAMPLES", "40"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])  # fmt: skip

numbers = st.one_of(
    st.integers(-(10**12), 10**12),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, -1, 1e308, -1e308, 1e-320, math.nan, math.inf, -math.inf]),
)
scalars = st.one_of(st.none(), st.booleans(), numbers, st.text(max_size=12))
junk = st.recursive(
    scalars,
    lambda c: st.one_of(st.lists(c, max_size=6), st.dictionaries(st.text(max_size=8), c, max_size=6)),
    max_leaves=30,
)


def paths_of(doc, prefix=()):
    """Every (path) into a JSON-like document."""
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from paths_of(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from paths_of(v, (*prefix, i))


def mutate(doc, data):
    """Replace a random subtree by junk, delete it, or leave the document whole."""
    doc = copy.deepcopy(doc)
    paths = list(paths_of(doc))[1:]
    if not paths:
        return data.draw(junk)
    path = data.draw(st.sampled_from(paths))
    parent = doc
    for k in path[:-1]:
        parent = parent[k]
    how = data.draw(st.sampled_from(["replace", "delete", "number"]))
    if how == "delete":
        del parent[path[-1]]
    elif how == "number":
        parent[path[-1]] = data.draw(numbers)
    else:
        parent[path[-1]] = data.draw(junk)
    return doc


def as_text(doc, data) -> str:
    """The document as JSON text, sometimes truncated at a random place."""
    text = json.dumps(doc, allow_nan=True)
    if data.draw(st.booleans()):
        text = text[: data.draw(st.integers(0, max(0, len(text) - 1)))]
    return text


#: peak memory a loader may take: this multiple of its input's size, plus a constant for the
#: loader's own working set (a parsed document, the robot model it validates against)
MEMORY_FACTOR, MEMORY_BASE = 200, 48 * 2**20


def only_input_errors(fn, *args, size: int | None = None):
    """fn(*args): its value, or None after an InputError of one line. With ``size`` (the input's
    bytes), also the memory bound: the traced peak stays under MEMORY_FACTOR · size + MEMORY_BASE."""
    import tracemalloc

    if size is not None:
        tracemalloc.start()
    try:
        return fn(*args)
    except InputError as e:
        assert str(e) and "\n" not in e.message.strip(), e
        return None
    finally:
        if size is not None:
            _, peak = tracemalloc.get_traced_memory()
            tracemalloc.stop()
            assert peak <= MEMORY_FACTOR * size + MEMORY_BASE, f"peak {peak / 2**20:.1f} MiB for {size} input bytes"


@pytest.fixture(scope="module", autouse=True)
def _loaders_imported():
    """Import every loader (and what each imports lazily) once, so an example's traced memory
    is its work, not a first import."""
    import pypcd4  # noqa: F401
    import trimesh  # noqa: F401

    import elmp.data.dataset  # noqa: F401
    import elmp.geometry.cloud  # noqa: F401
    import elmp.policy.checkpoint  # noqa: F401
    import elmp.problems.importers  # noqa: F401
    import elmp.problems.io  # noqa: F401
    import elmp.viz.scene_data  # noqa: F401
    from elmp.robot.description import panda

    panda()  # the robot description problem files are validated against (built once, cached)


PROBLEMS = json.loads((FIXTURES / "interfaces_example.json").read_text())


@FUZZ
@given(data=st.data())
def test_problem_files(tmp_path, data):
    from elmp.problems.io import load_problems

    path = tmp_path / "p.json"
    path.write_text(as_text(mutate(PROBLEMS, data), data))
    ps = only_input_errors(load_problems, path, size=path.stat().st_size)
    if ps is not None:
        for p in ps.problems:  # what loads is finite and well-formed
            assert np.isfinite(p.start).all() and np.isfinite(p.target.position).all()


@FUZZ
@given(data=st.data())
def test_trajectory_files(tmp_path, data):
    from elmp.viz.scene_data import load_trajectories

    good = {"format": "elmp.trajectory/1", "problem_id": "p", "dt": 0.08, "configurations": [[0.0] * 7, [0.1] * 7],
            "success": True, "status": "ok", "planning_time_s": 0.1}  # fmt: skip
    path = tmp_path / "t.json"
    path.write_text(as_text(mutate([good, good], data), data))
    out = only_input_errors(load_trajectories, path, size=path.stat().st_size)
    if out is not None:
        assert all(np.isfinite(t.configurations).all() and t.configurations.shape[1] == 7 for t in out)


def yaml_text(doc, data) -> str:
    text = yaml.safe_dump(doc, sort_keys=False)
    if data.draw(st.booleans()):
        text = text[: data.draw(st.integers(0, max(0, len(text) - 1)))]
    return text


@FUZZ
@given(data=st.data())
def test_robometrics_files(tmp_path, data):
    from elmp.problems.importers import import_robometrics

    doc = yaml.safe_load((FIXTURES / "formats" / "robometrics_demo_set.yaml").read_text())
    first = next(iter(doc))
    small = {first: doc[first][:2]}  # two problems keep each example fast
    path = tmp_path / "r.yaml"
    path.write_text(yaml_text(mutate(small, data), data))
    out = only_input_errors(import_robometrics, path, size=path.stat().st_size)
    if out is not None:
        assert len(json.dumps([p.to_dict() for p in out])) < 50 * max(1, path.stat().st_size) + 10_000


@FUZZ
@given(data=st.data())
def test_moveit_files(tmp_path, data):
    from elmp.problems.importers import import_moveit

    which = data.draw(st.sampled_from(["scene", "request"]))
    scene = yaml.safe_load((FIXTURES / "formats" / "moveit_scene_attached_example.yaml").read_text())
    req = yaml.safe_load((FIXTURES / "formats" / "moveit_request_example.yaml").read_text())
    (tmp_path / "s.yaml").write_text(yaml_text(mutate(scene, data) if which == "scene" else scene, data))
    (tmp_path / "q.yaml").write_text(yaml_text(mutate(req, data) if which == "request" else req, data))
    size = (tmp_path / "s.yaml").stat().st_size + (tmp_path / "q.yaml").stat().st_size
    only_input_errors(import_moveit, tmp_path / "s.yaml", tmp_path / "q.yaml", size=size)


@pytest.fixture(scope="module")
def checkpoint_bytes(tmp_path_factory):
    from elmp.policy.checkpoint import fresh_checkpoint, save_checkpoint

    tiny = __import__("elmp.policy.presets", fromlist=["get_preset"]).get_preset("tiny")
    path = tmp_path_factory.mktemp("ck") / "c.pt"
    save_checkpoint(str(path), fresh_checkpoint(tiny.network("elmp"), tiny.observation))
    return path.read_bytes()


@FUZZ
@given(data=st.data())
def test_checkpoints(tmp_path, checkpoint_bytes, data):
    from elmp.policy.checkpoint import load_policy

    b = bytearray(checkpoint_bytes)
    how = data.draw(st.sampled_from(["truncate", "flip", "garbage"]))
    if how == "truncate":
        b = b[: data.draw(st.integers(0, len(b) - 1))]
    elif how == "flip":
        for _ in range(data.draw(st.integers(1, 20))):
            b[data.draw(st.integers(0, len(b) - 1))] ^= 0xFF
    else:
        b = bytearray(data.draw(st.binary(max_size=2000)))
    path = tmp_path / "c.pt"
    path.write_bytes(bytes(b))
    try:
        only_input_errors(load_policy, str(path), size=max(1, len(b)))
    except RuntimeError as e:  # a corrupted tensor payload whose structure survived
        pytest.fail(f"corrupted checkpoint gave {type(e).__name__}: {e}")


@FUZZ
@given(data=st.data())
def test_hdf5_expert_files(tmp_path, data):
    from elmp.data.dataset import ExpertDataset

    src = (Path(__file__).parents[1] / "artifacts" / "expert-cpu.h5").read_bytes()[:200_000]
    cut = data.draw(st.integers(0, len(src)))
    path = tmp_path / "d.h5"
    path.write_bytes(src[:cut] if data.draw(st.booleans()) else data.draw(st.binary(max_size=4000)))
    only_input_errors(ExpertDataset, str(path), size=max(1, path.stat().st_size))


@pytest.fixture(scope="module")
def cloud_files(tmp_path_factory):
    """A small cloud as the bytes of each format elmp reads."""
    import trimesh
    from pypcd4 import PointCloud as PCD

    d = tmp_path_factory.mktemp("clouds")
    pts = np.random.default_rng(0).uniform(-0.5, 0.5, (300, 3))
    np.save(d / "c.npy", pts)
    trimesh.PointCloud(pts).export(d / "c.ply")
    PCD.from_xyz_points(pts.astype(np.float32)).save(str(d / "c.pcd"))
    return {s: (d / f"c{s}").read_bytes() for s in (".npy", ".ply", ".pcd")}


@FUZZ
@given(data=st.data())
def test_point_cloud_files(tmp_path, cloud_files, data):
    from elmp.geometry.cloud import load_cloud

    suffix = data.draw(st.sampled_from(sorted(cloud_files)))
    b = bytearray(cloud_files[suffix])
    how = data.draw(st.sampled_from(["truncate", "flip", "garbage", "header"]))
    if how == "truncate":
        b = b[: data.draw(st.integers(0, len(b) - 1))]
    elif how == "flip":
        for _ in range(data.draw(st.integers(1, 20))):
            b[data.draw(st.integers(0, len(b) - 1))] ^= 0xFF
    elif how == "header":  # the header's numbers (point counts, shapes) replaced by huge or negative ones
        import re

        nums = list(re.finditer(rb"\d+", bytes(b[:400])))
        if nums:
            m = data.draw(st.sampled_from(nums))
            new = str(data.draw(st.sampled_from([0, -1, 10**9, 10**18, 3]))).encode()
            b = b[: m.start()] + new + b[m.end() :]
    else:
        b = bytearray(data.draw(st.binary(max_size=2000)))
    path = tmp_path / f"c{suffix}"
    path.write_bytes(bytes(b))
    pts = only_input_errors(load_cloud, path, size=max(1, len(b)))
    if pts is not None:
        assert pts.ndim == 2 and pts.shape[1] == 3 and len(pts) >= 1 and np.isfinite(pts).all()


def test_the_memory_bound_is_enforced():
    """The property's memory check sees numpy's allocations (an alias bomb's would fail it)."""
    with pytest.raises(AssertionError, match="peak"):
        only_input_errors(lambda: np.ones(2 * MEMORY_BASE // 8 + 1), size=1)
    assert only_input_errors(lambda: np.ones(1000).sum(), size=1) == 1000.0


# ----------------------------------------------------------------------------- what the fuzzer found
def test_found_a_trajectory_status_that_is_not_a_string():
    from elmp.types import Trajectory

    with pytest.raises(InputError) as e:
        Trajectory.from_dict({"problem_id": "p", "configurations": [[0.0] * 7], "status": []})
    assert e.value.field == "trajectory.status"


def test_found_touch_links_that_are_not_a_list(tmp_path):
    from elmp.problems.importers import import_moveit

    scene = yaml.safe_load((FIXTURES / "formats" / "moveit_scene_attached_example.yaml").read_text())
    scene["robot_state"]["attached_collision_objects"][0]["touch_links"] = 1
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(scene))
    with pytest.raises(InputError) as e:
        import_moveit(tmp_path / "s.yaml", FIXTURES / "formats" / "moveit_request_example.yaml")
    assert e.value.field.endswith("touch_links")


def test_found_a_checkpoint_whose_sizes_do_not_build(tmp_path, checkpoint_bytes):
    import io

    import torch

    from elmp.policy.checkpoint import load_policy, save_checkpoint

    ck = torch.load(io.BytesIO(checkpoint_bytes), weights_only=True)
    ck["observation"].update(n_robot=2, n_scene=2, n_target=2)  # fewer points than the network's centres
    save_checkpoint(str(tmp_path / "c.pt"), ck)
    with pytest.raises(InputError, match="cannot be built"):
        load_policy(str(tmp_path / "c.pt"))


def test_found_a_pcd_whose_header_makes_the_reader_allocate_a_gigabyte(tmp_path, cloud_files):
    """Two flipped bytes in 'DATA binary' (3.7 KB file): pypcd4 allocated 993 MiB. Now the header
    is checked first: a DATA line that is not a known mode, or more points than the file holds."""
    from elmp.geometry.cloud import load_cloud

    b = bytearray(cloud_files[".pcd"])
    i = b.index(b"DATA binary") + 5
    b[i] ^= 0xFF
    b[i + 1] ^= 0xFF
    (tmp_path / "a.pcd").write_bytes(bytes(b))
    with pytest.raises(InputError, match="DATA must be"):
        load_cloud(tmp_path / "a.pcd")
    assert only_input_errors(load_cloud, tmp_path / "a.pcd", size=len(b)) is None  # and within the memory bound
    huge = bytes(cloud_files[".pcd"]).replace(b"POINTS 300", b"POINTS 1999999").replace(b"WIDTH 300", b"WIDTH 1999999")
    (tmp_path / "b.pcd").write_bytes(huge)
    with pytest.raises(InputError, match="more than the file"):
        load_cloud(tmp_path / "b.pcd")


# --------------------------------------------------------------------------- timed trajectory files, numeric flags
@pytest.fixture(scope="module")
def timed_trajectory():
    """A real timed trajectory (a straight joint path, timed by TOPP-RA) as its JSON dict."""
    from elmp.robot.description import panda
    from elmp.timing import with_timing
    from elmp.types import Trajectory

    robot = panda()
    q = np.linspace(robot.neutral, robot.neutral + 0.3, 12)
    return with_timing(Trajectory("p", q, extras={"success": True, "status": "ok"}), robot).to_dict()


@FUZZ
@given(data=st.data())
def test_trajectory_files_on_their_way_to_a_controller(tmp_path, timed_trajectory, data):
    """export --trust-file: the file's arrays, limits and times are checked; a written export has
    exactly one row per configuration."""
    from elmp.timing import export_text, reverified_for_export
    from elmp.viz.scene_data import load_trajectories

    path = tmp_path / "t.json"
    path.write_text(as_text(mutate(timed_trajectory, data), data))

    def run(p):
        [t] = load_trajectories(p)
        t, _ = reverified_for_export(t, None)
        return t, export_text(t, "csv")

    out = only_input_errors(run, path, size=path.stat().st_size)
    if out is not None:
        t, text = out
        assert len(text.strip().splitlines()) == len(t.configurations) + 1


flag_values = st.one_of(
    numbers.map(str), st.text(max_size=8), st.sampled_from(["1e-30", "nan", "-inf", "1e400", "0x10"])
)


@FUZZ
@given(data=st.data())
def test_numeric_flags(tmp_path, data, capsys):
    """Random values for the numeric flags of depth-cloud and problems: exit 0 or 2, one line on
    an error, never a traceback or an internal error."""
    from elmp.cli import main

    depth = tmp_path / "d.npy"
    if not depth.exists():
        np.save(depth, np.full((16, 16), 1.0))
    verb = data.draw(st.sampled_from(["depth-cloud", "problems"]))
    if verb == "depth-cloud":
        argv = ["depth-cloud", str(depth), "--out", str(tmp_path / "c.npy")]
        given_flags = {"--fx": "20", "--fy": "20", "--cx": "8", "--cy": "8"}
        for flag in data.draw(st.lists(st.sampled_from(["--fx", "--fy", "--cx", "--cy", "--voxel", "--max-depth",
                                                         "--depth-scale"]), max_size=3)):  # fmt: skip
            given_flags[flag] = data.draw(flag_values)
    else:
        argv = ["problems", "--env", "tabletop", "--out", str(tmp_path / "p.json")]
        given_flags = {"--n": "1"}
        for flag in data.draw(st.lists(st.sampled_from(["--n", "--seed"]), max_size=2)):
            given_flags[flag] = data.draw(flag_values)
        if given_flags["--n"].strip().lstrip("+").isdigit() and int(given_flags["--n"]) > 2:
            given_flags["--n"] = "2"  # (valid but slow: sampling is not what is fuzzed)
    for k, v in given_flags.items():
        argv += [f"{k}={v}"]
    try:
        code = main(argv)
    except SystemExit as e:  # argparse's own refusal of a malformed value: exit 2 with usage
        code = e.code
    err = capsys.readouterr().err
    assert code in (0, 2), (argv, code, err)
    assert "Traceback" not in err and "internal error" not in err, (argv, err)
