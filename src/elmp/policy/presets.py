"""Named configurations: ``paper`` (the paper's sizes), ``cpu`` (what fits 2 cores) and
``tiny`` (smoke runs and tests).

Each stage reads the part it needs: point counts (observation), network sizes, training batch.
``paper`` is the configuration of the paper / MπNets (GPU users); ``cpu`` is sized so that BC
and APG train in hours on 2 CPU cores (FLOPs per step in the issue notes and
``benchmarks/bench_policy.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from elmp.errors import InputError
from elmp.policy.config import NetworkConfig, PointNetOptions, SAConfig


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
    net: NetworkConfig  # kind "elmp"; network(kind) gives the others at the same sizes
    bc_batch_size: int = 16
    apg_batch_size: int = 48
    bc_traj_batch_size: int = 8  # trajectories per BC step for the "local" kind (all their waypoints)

    def network(self, kind: str = "elmp") -> NetworkConfig:
        """The preset's network of ``kind``: the shared sizes, and the preset's kind options where
        they are that kind's (the PointNet++ kinds share theirs), else the kind's defaults."""
        from elmp.policy.config import network_kind

        cls = network_kind(kind).options
        opts = self.net.options if cls is not None and isinstance(self.net.options, cls) else None
        return replace(self.net, kind=kind, options=opts)


PRESETS = {
    # the paper's: MπNets' encoder and head sizes, the paper's point counts and batches
    "paper": Preset(
        "paper",
        ObservationPreset(n_robot=2048, n_tool=256, n_scene=4096, n_target=128),
        NetworkConfig(),
        bc_batch_size=16,
        apg_batch_size=48,
    ),
    # half the points, a quarter of the centres, narrower layers: ~50x fewer FLOPs per step
    "cpu": Preset(
        "cpu",
        ObservationPreset(n_robot=1024, n_tool=128, n_scene=2048, n_target=64),
        NetworkConfig(
            options=PointNetOptions(
                SAConfig(128, 0.08, 32, (32, 32, 64)), SAConfig(32, 0.3, 32, (64, 64, 128)), (128, 256, 256)
            ),
            q_encoder=(32, 64),
            pose_encoder=(64, 64),
            tool_encoder=(32, 32),
            decoder=(512, 256, 256),
        ),
        bc_batch_size=64,
        apg_batch_size=16,
        bc_traj_batch_size=8,
    ),
    # smoke runs and tests: a network that builds and steps in milliseconds; learns nothing useful
    "tiny": Preset(
        "tiny",
        ObservationPreset(n_robot=64, n_tool=16, n_scene=64, n_target=16),
        NetworkConfig(
            options=PointNetOptions(SAConfig(16, 0.1, 8, (16, 16)), SAConfig(8, 0.3, 8, (16, 32)), (32, 32)),
            q_encoder=(16,),
            pose_encoder=(16,),
            tool_encoder=(8,),
            decoder=(32, 32),
        ),
        bc_batch_size=8,
        apg_batch_size=2,
        bc_traj_batch_size=2,
    ),
}


def get_preset(name: str) -> Preset:
    if name not in PRESETS:
        raise InputError(f"unknown preset {name!r}; known: {sorted(PRESETS)}", "preset")
    return PRESETS[name]
