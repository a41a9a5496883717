"""``elmp demo`` end to end (reduced size here; CI also runs the default once, see .ci/run)."""

from elmp.cli import main
from elmp.demo import DEMO_SEED, demo_problems, run_demo
from elmp.problems.seeds import is_heldout
from elmp.viz.html import read_page_data


def test_demo_problems_are_heldout_and_deterministic():
    a = demo_problems(1, ("tabletop", "bin"))
    b = demo_problems(1, ("tabletop", "bin"))
    assert [p.id for p in a] == [p.id for p in b] == [f"tabletop-{DEMO_SEED}-000000", f"bin-{DEMO_SEED + 4}-000000"]
    assert all(is_heldout(p.id) and p.tool is not None for p in a)


def test_demo_runs_end_to_end(tmp_path):
    r = run_demo(n_per_env=1, envs=("cubby", "cabinet"), html=str(tmp_path / "d.html"), max_steps=6, threads=1,
                 planner="policy")  # fmt: skip
    assert len(r.records) == len(r.trajectories) == 2 and r.metrics["n"] == 2
    assert all(rec.collision is not None for rec in r.records)  # judged by the mesh checker
    assert all(1 <= len(t.configurations) <= 7 for t in r.trajectories)
    page = read_page_data(r.html)
    assert len(page["views"]) == 2


def test_demo_verb_prints_the_table_and_writes_the_page(tmp_path, capsys):
    html, js = tmp_path / "demo.html", tmp_path / "m.json"
    argv = ["demo", "--n-per-env", "1", "--envs", "dresser", "--html", str(html), "--json", str(js), "--threads",
            "1", "--quiet"]  # fmt: skip
    assert main(argv) == 0  # the default: the hybrid planner, which finishes what the model does not
    out = capsys.readouterr().out
    assert "dresser-9902-000000" in out and "success 1/1" in out and " ok " in out
    assert html.exists() and js.exists()


def test_demo_bad_input_exits_2(capsys):
    assert main(["demo", "--n-per-env", "0", "--quiet", "--no-html"]) == 2
    assert "n_per_env" in capsys.readouterr().err
    assert main(["demo", "--envs", "kitchen", "--quiet", "--no-html"]) == 2
