"""A new scene family is its module plus one line of the registry: sampled, written, read and
planned by the house without any other change."""

import dataclasses
import types

import numpy as np

from elmp.scenes import registry, tabletop


def _bare(env):
    """A toy family: tabletop's table without its objects."""

    def strip(sample):
        scene = dataclasses.replace(sample.scene, obstacles=sample.scene.obstacles[:1])
        return dataclasses.replace(sample, env="bare", scene=scene)

    return types.SimpleNamespace(sample=lambda rng: strip(tabletop.sample(rng)),
                                 build=lambda seed: strip(tabletop.build(seed)))  # fmt: skip


def test_a_registered_family_is_sampled_saved_loaded_and_planned(monkeypatch, tmp_path):
    from elmp.planning.registry import get_planner
    from elmp.problems.io import ProblemSet, load_problems, save_problems
    from elmp.problems.sampling import sample_problems
    from elmp.verification.verify import verify

    monkeypatch.setitem(registry.FAMILIES, "bare", _bare("bare"))
    problems = sample_problems("bare", 2, seed=20_000)
    assert [p.env for p in problems] == ["bare", "bare"] and all(len(p.scene.obstacles) == 1 for p in problems)
    save_problems(ProblemSet(problems), str(tmp_path / "p.json"))
    back = load_problems(str(tmp_path / "p.json")).problems
    assert [p.id for p in back] == [p.id for p in problems]
    np.testing.assert_array_equal(back[0].start, problems[0].start)
    [t] = get_planner("rrtconnect", time_limit=2.0).plan_many(back[:1])
    t, _ = verify(back[0], t)
    assert t.result is not None and t.status is not None  # judged like any family's path
