"""The policy network kinds (no torch here: the command line's parser lists them)."""

POINTNET_KINDS = ("elmp", "mpinets", "bbox")  # PolicyNet: PointNet++ over the whole cloud per step
KINDS = (*POINTNET_KINDS, "local")  # local: elmp.policy.local.LocalPolicyNet
