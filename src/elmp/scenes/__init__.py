"""Procedural scene families (MπNets-style): tabletop, cubby, dresser for training, and the
unseen cabinet and bin.

``sample_environment(name, rng)`` returns an :class:`EnvironmentSample`: the :class:`~elmp.types.Scene`
(obstacles in the robot base frame, ``extras`` with ``env``, ``seed``, ``variant`` and the
``goal_region`` / ``start_region`` boxes) and the samplers of candidate TCP poses for the goal
and (where the family has one) the start.
"""

from elmp.scenes.base import EnvironmentSample, Region, intersects_keepout
from elmp.scenes.registry import (
    BUILDERS,
    ENVIRONMENTS,
    TRAINING_ENVS,
    UNSEEN_ENVS,
    environment_from_seed,
    sample_environment,
)

__all__ = [
    "BUILDERS",
    "ENVIRONMENTS",
    "EnvironmentSample",
    "Region",
    "TRAINING_ENVS",
    "UNSEEN_ENVS",
    "environment_from_seed",
    "intersects_keepout",
    "sample_environment",
]
