"""The evaluation protocol's constants (MπNets, as the paper extends it), stated once.

A rollout stops when the TCP is within :data:`POSITION_TOLERANCE_M` and
:data:`ORIENTATION_TOLERANCE_DEG` of the target, or after :data:`MAX_STEPS`; waypoints are
:data:`DT` seconds apart (SPARC); paths are collision-checked after :data:`INTERPOLATION_FACTOR`x
interpolation. Success = within both tolerances and no collision. This module imports nothing:
every layer (robot, policy, evaluation, deploy) may use it.
"""

POSITION_TOLERANCE_M = 0.01  # m
ORIENTATION_TOLERANCE_DEG = 15.0  # degrees, geodesic
MAX_STEPS = 150  # rollout step cap
DT = 0.08  # s between waypoints of a rollout
INTERPOLATION_FACTOR = 3  # configurations checked per edge of a path
