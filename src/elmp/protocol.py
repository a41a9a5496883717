"""The evaluation protocol's constants (MπNets, as the paper extends it), stated once.

A rollout stops when the TCP is within :data:`POSITION_TOLERANCE_M` and
:data:`ORIENTATION_TOLERANCE_DEG` of the target, or after :data:`MAX_STEPS`; waypoints are
:data:`DT` seconds apart (SPARC); paths are collision-checked after :data:`INTERPOLATION_FACTOR`x
interpolation in MπNets' protocol — elmp's verification instead checks the whole executed path
continuously (:mod:`elmp.robot.swept`), after bounding every joint step between waypoints by
:data:`MAX_JOINT_STEP_RAD`. Success = within both tolerances and no collision. This module imports nothing:
every layer (robot, policy, evaluation, deploy) may use it.
"""

POSITION_TOLERANCE_M = 0.01  # m
ORIENTATION_TOLERANCE_DEG = 15.0  # degrees, geodesic
MAX_STEPS = 150  # rollout step cap
DT = 0.08  # s between waypoints of a rollout
INTERPOLATION_FACTOR = 3  # configurations checked per edge of a path
MAX_JOINT_STEP_RAD = 0.1  # rad: the largest joint step between consecutive waypoints of a verified path
