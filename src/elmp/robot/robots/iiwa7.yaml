# The KUKA LBR iiwa of pybullet's data (kuka_iiwa/model.urdf), a tool on its flange, no gripper.
# The model's link lengths (0.36 / 0.42 / 0.40 m between the shoulder, elbow and wrist) are the
# LBR iiwa 14 R820's; the limits are that arm's: positions from the URDF (= the datasheet),
# velocities from KUKA's LBR iiwa brochure (85, 85, 100, 75, 130, 135, 135 deg/s), accelerations
# the averages measured by C. Larsen (Chalmers 2019, Table 4), as drake's iiwa_description
# records them. KUKA publishes no jerk limits: 500 x the acceleration, the Panda datasheet's ratio.
# The name follows the shared interface (INTERFACES.md: `iiwa7`). Units: rad, rad/s, rad/s², rad/s³, m.
name: iiwa7
urdf: pybullet_data/kuka_iiwa/model.urdf
joints: [lbr_iiwa_joint_1, lbr_iiwa_joint_2, lbr_iiwa_joint_3, lbr_iiwa_joint_4, lbr_iiwa_joint_5, lbr_iiwa_joint_6, lbr_iiwa_joint_7]
lower: [-2.96705972839, -2.09439510239, -2.96705972839, -2.09439510239, -2.96705972839, -2.09439510239, -3.05432619099]
upper: [2.96705972839, 2.09439510239, 2.96705972839, 2.09439510239, 2.96705972839, 2.09439510239, 3.05432619099]
velocity: [1.4835, 1.4835, 1.7453, 1.3090, 2.2689, 2.3562, 2.3562]
acceleration: [8.57, 8.57, 8.74, 11.36, 12.23, 15.72, 15.72]
jerk: [4285.0, 4285.0, 4370.0, 5680.0, 6115.0, 7860.0, 7860.0]
neutral: [0.0, 0.6, 0.0, -1.2, 0.0, 1.0, 0.0]
flange: lbr_iiwa_link_7
tcp: {parent: lbr_iiwa_link_7, xyz: [0.0, 0.0, 0.045]}  # the flange face, 45 mm beyond the joint-7 frame
tool_allowed_links: [lbr_iiwa_link_7]
gripper_links: [lbr_iiwa_link_7]  # the end effector drawn and sampled at the target: the last link (no hand)
