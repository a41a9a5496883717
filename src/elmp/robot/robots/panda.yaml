# The Franka Emika Panda with its hand (elmp's default robot). Limits: the Franka datasheet
# (frankaemika.github.io/docs/control_parameters.html); the URDF in pybullet_data carries older,
# wider ones. Units: rad, rad/s, rad/s², rad/s³, m.
name: panda
urdf: pybullet_data/franka_panda/panda.urdf
joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
lower: [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
upper: [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
velocity: [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61]
acceleration: [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]
jerk: [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0]
neutral: [-0.018, -0.760, 0.020, -2.342, 0.030, 1.541, 0.753]
flange: panda_link8
tcp: {parent: panda_hand, xyz: [0.0, 0.0, 0.1034]}
fixed_joints: {panda_finger_joint1: 0.04, panda_finger_joint2: 0.04}  # fingers fully open
tool_allowed_links: [panda_link7, panda_link8, panda_hand, panda_leftfinger, panda_rightfinger]
gripper_links: [panda_hand, panda_leftfinger, panda_rightfinger]
gripper: {frames: [panda_leftfinger, panda_rightfinger], range: [0.0, 0.04]}
ik: {analytic: frankik, free_joint: 6}
