"""Named configurations: ``paper`` (the sizes of SPEC §4) and ``cpu`` (what fits 2 cores).

Each stage reads the part it needs; the learning issues add network and training sizes here.
"""

from __future__ import annotations

from dataclasses import dataclass

from elmp.errors import InputError


@dataclass(frozen=True)
class ObservationPreset:
    """Point counts of the segmented observation cloud (class 0 robot+tool, 1 scene, 2 target)."""

    n_robot: int  # robot + tool points, from FK at the current q
    n_tool: int  # of those, on the tool (the robot gets them when there is no tool)
    n_scene: int
    n_target: int  # gripper + tool at the target pose

    @property
    def total(self) -> int:
        return self.n_robot + self.n_scene + self.n_target


@dataclass(frozen=True)
class Preset:
    name: str
    observation: ObservationPreset


PRESETS = {
    "paper": Preset("paper", ObservationPreset(n_robot=2048, n_tool=256, n_scene=4096, n_target=128)),
    "cpu": Preset("cpu", ObservationPreset(n_robot=1024, n_tool=128, n_scene=2048, n_target=64)),
}


def get_preset(name: str) -> Preset:
    if name not in PRESETS:
        raise InputError(f"unknown preset {name!r}; known: {sorted(PRESETS)}", "preset")
    return PRESETS[name]
