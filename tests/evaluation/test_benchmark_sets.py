"""elmp benchmark-sets: the held-out sets with reserved seeds, their README / manifest, bad input."""

from __future__ import annotations

import json
from types import SimpleNamespace

import pytest

from elmp.cli import main
from elmp.errors import InputError
from elmp.evaluation.benchmark_sets import SETS, check_base_seed, check_heldout
from elmp.problems.io import load_problems
from elmp.problems.seeds import HELDOUT, check_training_ids, is_heldout, seed_of


@pytest.fixture(scope="module")
def sets_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "sets"
    assert main(["benchmark-sets", "--out", str(out), "--n-per-env", "1", "--quiet"]) == 0
    return out


def test_every_set_is_written_with_held_out_seeds(sets_dir):
    expected = {
        "heldout": [("tabletop", 9000), ("cubby", 9001), ("dresser", 9002)],
        "hard": [("tabletop", 9100), ("cubby", 9101), ("dresser", 9102)],
        "cabinet": [("cabinet", 9200)],
        "bin": [("bin", 9300)],
    }
    for name, parts in expected.items():
        ps = load_problems(sets_dir / f"{name}.json")
        assert [(p.env, seed_of(p.id)) for p in ps.problems] == parts
        assert all(is_heldout(p.id) and p.id.endswith("-000000") for p in ps.problems)
        assert all(p.hard == (name == "hard") for p in ps.problems)
        assert all(p.tool is not None and p.goal_configuration is not None for p in ps.problems)
        assert ps.extras["benchmark_set"] == name
        with pytest.raises(InputError, match="reserved evaluation seeds"):  # training refuses them
            check_training_ids([p.id for p in ps.problems])
    m = json.loads((sets_dir / "manifest.json").read_text())
    assert [s["name"] for s in m["sets"]] == list(SETS) and m["n_per_env"] == 1 and m["base_seed"] == 9000
    assert [s["n"] for s in m["sets"]] == [3, 3, 1, 1]
    readme = (sets_dir / "README.md").read_text()
    for text in ("heldout.json", "hard.json", "cabinet.json", "bin.json", "9000–9999", "cubby: 9101", "bin: 9300"):
        assert text in readme


def test_problems_are_problem_i_of_their_seed(sets_dir):
    """The set is reproducible anywhere: problem i of (env, seed) from its own RNG."""
    from elmp.problems.sampling import sample_problem_at

    p = load_problems(sets_dir / "bin.json").problems[0]
    assert sample_problem_at("bin", 9300, 0).to_dict() == p.to_dict()


def test_base_seed_and_sizes_are_checked(tmp_path, capsys):
    for argv, field in (
        (["--seed", "8999"], "--seed"),
        (["--seed", str(HELDOUT.stop - 1)], "--seed"),
        (["--n-per-env", "0"], "--n-per-env"),
        (["--workers", "0"], "--workers"),
    ):
        out = tmp_path / "x"
        assert main(["benchmark-sets", "--out", str(out), *argv, "--quiet"]) == 2
        err = capsys.readouterr().err
        assert field in err and err.count("\n") == 1
        assert not out.exists()
    assert check_base_seed(9697) == 9697


def test_check_heldout():
    ok = [SimpleNamespace(id="cubby-9001-000003"), SimpleNamespace(id="external/mbm-17")]
    check_heldout(ok)
    with pytest.raises(InputError, match="tabletop-7-000000"):
        check_heldout(ok + [SimpleNamespace(id="tabletop-7-000000")])
