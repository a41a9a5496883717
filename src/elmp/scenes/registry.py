"""The scene families by name: ``sample_environment(name, rng)`` and ``environment_from_seed``."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from elmp.errors import InputError
from elmp.scenes import bin as bin_family
from elmp.scenes import cabinet, cubby, dresser, tabletop
from elmp.scenes.base import EnvironmentSample

#: the scene families: name -> its module, which has ``sample(rng) -> EnvironmentSample`` (a fresh
#: scene drawn from ``rng`` only) and ``build(seed) -> EnvironmentSample`` (the scene recorded as
#: ``extras["seed"]``). A new family is its module plus one line here.
FAMILIES = {
    "tabletop": tabletop,
    "cubby": cubby,
    "dresser": dresser,
    "cabinet": cabinet,
    "bin": bin_family,
}
#: name -> ``sample(rng) -> EnvironmentSample``
ENVIRONMENTS: dict[str, Callable[[np.random.Generator], EnvironmentSample]] = {
    name: module.sample for name, module in FAMILIES.items()
}
#: name -> ``build(seed) -> EnvironmentSample``
BUILDERS: dict[str, Callable[[int], EnvironmentSample]] = {name: module.build for name, module in FAMILIES.items()}
TRAINING_ENVS = ("tabletop", "cubby", "dresser")
UNSEEN_ENVS = ("cabinet", "bin")


def _check(name: str) -> None:
    if name not in FAMILIES:  # (FAMILIES itself, not the views above: a family registered later counts)
        raise InputError(f"unknown env {name!r}; known: {', '.join(FAMILIES)}", "env")


def sample_environment(name: str, rng: np.random.Generator) -> EnvironmentSample:
    """A fresh scene of family ``name``, drawn from ``rng`` only."""
    _check(name)
    return FAMILIES[name].sample(rng)


def environment_from_seed(name: str, seed: int) -> EnvironmentSample:
    """Rebuild the scene of family ``name`` whose ``scene.extras["seed"]`` is ``seed``."""
    _check(name)
    return FAMILIES[name].build(int(seed))
