"""CLI flags from configuration dataclasses: one declaration of each default and type."""

import argparse
import dataclasses

import pytest

from elmp.cli import build_parser, main
from elmp.cli.flags import add_config_flags, config_kwargs
from elmp.training.config import APGConfig, APGLossWeights, BCConfig


def _sub(verb):
    p = build_parser()
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[verb]


@pytest.mark.parametrize("verb, classes", [("train-bc", [BCConfig]), ("finetune", [APGConfig, APGLossWeights])])
def test_every_flag_of_a_config_field_has_the_fields_default(verb, classes):
    actions = {a.dest: a for a in _sub(verb)._actions}
    n = 0
    for cls in classes:
        for f in dataclasses.fields(cls):
            if f.name in actions and f.default is not dataclasses.MISSING:
                assert actions[f.name].default == f.default, (verb, f.name)
                n += 1
    assert n >= 20


def test_parsed_flags_build_the_config():
    args = _sub("train-bc").parse_args(["--data", "d.h5", "--out", "o.pt", "--lr", "3e-4", "--kind", "local",
                                        "--goal-q", "--exact-clearance", "--grad-clip", "2"])  # fmt: skip
    cfg = BCConfig(**config_kwargs(BCConfig, args))
    assert cfg == dataclasses.replace(BCConfig("d.h5", "o.pt"), lr=3e-4, kind="local", goal_q=True,
                                      exact_clearance=True, grad_clip=2.0)  # fmt: skip
    args = _sub("finetune").parse_args(["--checkpoint", "c.pt", "--env", "cubby", "--out", "o.pt",
                                        "--no-self-margins", "--target-form", "distance"])  # fmt: skip
    w = APGLossWeights(**config_kwargs(APGLossWeights, args))
    assert w == APGLossWeights(self_margins=False, target_form="distance")


def test_a_bad_choice_exits_2_and_a_help_text_for_no_field_is_a_bug(capsys):
    with pytest.raises(SystemExit) as e:
        main(["train-bc", "--data", "d.h5", "--out", "o.pt", "--kind", "transformer"])
    assert e.value.code == 2 and "--kind" in capsys.readouterr().err
    with pytest.raises(ValueError, match="no field"):
        add_config_flags(argparse.ArgumentParser(), BCConfig, {"learning_rate": "typo"})


def test_activation_checkpointing_flags_default_to_the_networks_choice():
    """Neither flag: None (the network decides: local off, PointNet++ on); each flag forces it."""
    base = ["finetune", "--checkpoint", "c.pt", "--out", "o.pt"]
    p = build_parser()
    assert p.parse_args(base).activation_checkpointing is None
    assert p.parse_args([*base, "--activation-checkpointing"]).activation_checkpointing is True
    assert p.parse_args([*base, "--no-activation-checkpointing"]).activation_checkpointing is False
    with pytest.raises(SystemExit):
        p.parse_args([*base, "--activation-checkpointing", "--no-activation-checkpointing"])
