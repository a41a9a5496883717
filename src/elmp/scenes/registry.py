"""The scene families by name: ``sample_environment(name, rng)`` and ``environment_from_seed``."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from elmp.errors import InputError
from elmp.scenes import bin as bin_family
from elmp.scenes import cabinet, cubby, dresser, tabletop
from elmp.scenes.base import EnvironmentSample

#: name -> ``sample(rng) -> EnvironmentSample``
ENVIRONMENTS: dict[str, Callable[[np.random.Generator], EnvironmentSample]] = {
    "tabletop": tabletop.sample,
    "cubby": cubby.sample,
    "dresser": dresser.sample,
    "cabinet": cabinet.sample,
    "bin": bin_family.sample,
}
#: name -> ``build(seed) -> EnvironmentSample`` (the scene recorded as ``extras["seed"]``)
BUILDERS: dict[str, Callable[[int], EnvironmentSample]] = {
    "tabletop": tabletop.build,
    "cubby": cubby.build,
    "dresser": dresser.build,
    "cabinet": cabinet.build,
    "bin": bin_family.build,
}
TRAINING_ENVS = ("tabletop", "cubby", "dresser")
UNSEEN_ENVS = ("cabinet", "bin")


def _check(name: str) -> None:
    if name not in ENVIRONMENTS:
        raise InputError(f"unknown env {name!r}; known: {', '.join(ENVIRONMENTS)}", "env")


def sample_environment(name: str, rng: np.random.Generator) -> EnvironmentSample:
    """A fresh scene of family ``name``, drawn from ``rng`` only."""
    _check(name)
    return ENVIRONMENTS[name](rng)


def environment_from_seed(name: str, seed: int) -> EnvironmentSample:
    """Rebuild the scene of family ``name`` whose ``scene.extras["seed"]`` is ``seed``."""
    _check(name)
    return BUILDERS[name](int(seed))
