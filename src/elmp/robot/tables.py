"""What the numpy planning path reads of a robot model, without torch (:class:`RobotTables`)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np


class RobotTables:
    """What the numpy planning path reads of a robot model: the description ``robot``, its sphere
    model ``spheres`` and ``static_mask``, ``tcp_index``, and the joint limits ``lower`` /
    ``upper`` in float32 (a float32 policy's). Any other attribute is the torch
    :class:`~elmp.robot.model.RobotModel`'s (float32, CPU), built on first use."""

    def __init__(self, robot):
        from elmp.robot.spheres import sphere_model

        self.robot = robot
        self.spheres = sphere_model(robot)
        self.static_mask = np.asarray(self.spheres.static_mask(robot), dtype=bool)
        self.tcp_index = robot.frame_index(robot.tcp)
        self.lower = np.asarray(robot.lower, dtype=np.float32)
        self.upper = np.asarray(robot.upper, dtype=np.float32)

    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        full = self.__dict__.get("_full")
        if full is None:
            from elmp.robot.model import RobotModel

            full = self.__dict__["_full"] = RobotModel(self.robot, spheres=self.spheres)
        return getattr(full, name)


@lru_cache(maxsize=8)
def robot_tables(robot) -> RobotTables:
    """The :class:`RobotTables` of ``robot`` (a description), one per robot per process."""
    return RobotTables(robot)


__all__ = ["RobotTables", "robot_tables"]
