"""The elmp command line: verbs work end to end, bad input exits 2 with a reason naming the field."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from elmp.cli import main
from elmp.problems.io import load_problems

FIX = Path(__file__).parents[1] / "fixtures"


def test_problems_verb_writes_a_loadable_set(tmp_path, capsys):
    out = tmp_path / "p.json"
    assert main(["problems", "--env", "mixed", "--n", "3", "--seed", "4", "--out", str(out)]) == 0
    ps = load_problems(out)
    assert [p.env for p in ps.problems] == ["tabletop", "cubby", "dresser"]
    assert all(p.tool is not None for p in ps.problems)
    assert "wrote 3 mixed problems" in capsys.readouterr().out


def test_problems_verb_named_tool_and_hard(tmp_path):
    out = tmp_path / "p.json"
    assert main(["problems", "--env", "bin", "--n", "1", "--tool", "hammer-2", "--hard", "--out", str(out)]) == 0
    p = load_problems(out).problems[0]
    assert p.hard and p.tool.name == "hammer-2"


@pytest.mark.parametrize(
    "argv, field",
    [
        (["problems", "--env", "kitchen", "--n", "1"], "env"),
        (["problems", "--env", "cubby", "--n", "0"], "--n"),
        (["problems", "--env", "cubby", "--n", "1", "--tool", "spoon-1"], "tool"),
        (["train-bc", "--data", "expert.h5", "--data-limit", "0"], "data_limit"),
    ],
)
def test_bad_arguments_exit_2_naming_the_field(tmp_path, capsys, argv, field):
    out = tmp_path / "p.json"
    assert main(argv + ["--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert field in err and err.count("\n") == 1
    assert not out.exists()


def test_import_problems_robometrics(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert (
        main(
            [
                "import-problems",
                str(FIX / "formats" / "robometrics_demo_set.yaml"),
                "--format",
                "robometrics",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    ps = load_problems(out)
    assert len(ps.problems) > 0 and all(p.tool is None for p in ps.problems)
    assert "imported" in capsys.readouterr().out


def test_import_problems_moveit(tmp_path):
    out = tmp_path / "m.json"
    scene, req = FIX / "formats" / "moveit_scene_example.yaml", FIX / "formats" / "moveit_request_example.yaml"
    assert main(["import-problems", str(scene), str(req), "--format", "moveit", "--out", str(out)]) == 0
    assert len(load_problems(out).problems) == 1


def test_failed_import_leaves_existing_output_untouched(tmp_path, capsys):
    out = tmp_path / "keep.json"
    out.write_text("precious")
    bad = tmp_path / "bad.yaml"
    shutil.copy(FIX / "bad" / "bad_syntax.yaml", bad)
    assert main(["import-problems", str(bad), "--format", "robometrics", "--out", str(out)]) == 2
    assert "bad.yaml" in capsys.readouterr().err
    assert out.read_text() == "precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml", "keep.json"]


def test_missing_input_file(tmp_path, capsys):
    assert (
        main(
            [
                "import-problems",
                str(tmp_path / "nope.yaml"),
                "--format",
                "robometrics",
                "--out",
                str(tmp_path / "o.json"),
            ]
        )
        == 2
    )
    assert "nope.yaml" in capsys.readouterr().err


def test_robot_verb(capsys):
    assert main(["robot"]) == 0
    out = capsys.readouterr().out
    assert "sphere model:" in out and "panda_hand" in out


def _verbs():
    from elmp.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "verb")
    return sorted(sub.choices)


@pytest.mark.parametrize("verb", _verbs())
def test_every_verb_has_help_via_console_script(verb):
    exe = Path(sys.executable).with_name("elmp")
    r = subprocess.run([str(exe), verb, "--help"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "--seed" in r.stdout


def test_saved_problem_file_is_valid_json_with_format(tmp_path):
    out = tmp_path / "p.json"
    main(["problems", "--env", "cabinet", "--n", "1", "--out", str(out)])
    assert json.loads(out.read_text())["format"] == "elmp.problems/1"


def test_generate_data_needs_a_source(tmp_path, capsys):
    assert main(["generate-data", "--out", str(tmp_path / "d.h5")]) == 2
    assert "--problems" in capsys.readouterr().err
    assert main(["generate-data", "--env", "kitchen", "--n", "3", "--out", str(tmp_path / "d.h5")]) == 2
    assert "env" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []  # nothing written for a bad source


def test_plan_without_a_default_model_names_the_flag(tmp_path, capsys, monkeypatch):
    import elmp.checkpoints as cks

    monkeypatch.setattr(cks, "shipped_path", lambda name=cks.DEFAULT: str(tmp_path / "none.pt"))
    assert main(["problems", "--env", "cubby", "--n", "1", "--out", str(tmp_path / "p.json")]) == 0
    assert main(["plan", "--problems", str(tmp_path / "p.json"), "--out", str(tmp_path / "t.json"), "--quiet"]) == 2
    assert "--checkpoint" in capsys.readouterr().err


def test_compare_verb_pairs_two_record_files(tmp_path, capsys):
    from elmp.evaluation.runner import write_records
    from elmp.verification.record import TrajectoryRecord

    def recs(flags):
        return [TrajectoryRecord(f"tabletop-9000-{i:06d}", "tabletop", env_collision=f) for i, f in enumerate(flags)]

    a, b, out = tmp_path / "a.jsonl", tmp_path / "b.jsonl", tmp_path / "cmp.json"
    write_records(str(a), recs([True] * 6 + [False] * 4))
    write_records(str(b), recs([False] * 6 + [False] * 4))
    argv = ["compare", str(a), str(b), "--keys", "env_collision", "--labels", "bc", "apg", "--json", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "A = bc, B = apg" in text and "env_collision" in text and "0.0312" in text  # 2 * 0.5^6
    doc = json.loads(out.read_text())
    assert doc["comparisons"][0]["only_a"] == 6 and doc["comparisons"][0]["p_value"] == pytest.approx(2 / 64)
    assert main(["compare", str(tmp_path / "none.jsonl"), str(b)]) == 2
    assert "none.jsonl" in capsys.readouterr().err
    assert main(["compare", str(a), str(b), "--keys", "reached"]) == 2
    assert "key" in capsys.readouterr().err


def test_progress_bars_go_to_stderr_results_to_stdout(tmp_path, capsys):
    """``elmp … > results.txt`` gets the summary only; the bar is on stderr."""
    assert main(["problems", "--env", "tabletop", "--n", "1", "--seed", "5", "--out", str(tmp_path / "p.json")]) == 0
    cap = capsys.readouterr()
    assert "sampling tabletop" in cap.err and "sampling tabletop" not in cap.out
    assert "wrote 1 tabletop problems" in cap.out


def test_version_and_the_robots_verb(capsys):
    from elmp import __version__
    from elmp.cli import main

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.strip() == f"elmp {__version__}"
    assert main(["robots"]) == 0
    out = capsys.readouterr().out
    assert "panda" in out and "iiwa7" in out and "frankik" in out
