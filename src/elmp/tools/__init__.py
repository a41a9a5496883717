"""Tools held by the gripper: the :class:`Tool` type and the seeded procedural generator."""

from elmp.tools.generator import (
    MAX_TOOL_EXTENT,
    TOOL_FAMILIES,
    make_tool,
    sample_tool,
    tool_extent,
    tool_reach,
)
from elmp.tools.tool import MAX_TOOL_SPHERES, SPHERE_TOLERANCE, Tool

__all__ = [
    "MAX_TOOL_EXTENT",
    "MAX_TOOL_SPHERES",
    "SPHERE_TOLERANCE",
    "TOOL_FAMILIES",
    "Tool",
    "make_tool",
    "sample_tool",
    "tool_extent",
    "tool_reach",
]
