# BVH channels onto the OP3-class humanoid's leg joints (aplomb_motion::BvhMapping), for
# skeletons with the common names (Hips, LeftUpLeg, LeftLeg, LeftFoot, Right…), Y up, Z forward,
# X to the performer's left, lengths in cm. The robot has x forward, y left, z up, so a
# rotation about BVH X is a pitch about robot y, about Z a roll about robot x, about Y a yaw
# about robot z; `scale: -1` where the robot's joint axis points the other way (op3.yaml).
#   aplomb correct configs/op3.yaml walk.bvh --mapping configs/motions/op3_bvh_mapping.yaml \
#     --constraints configs/motions/walk_both_feet.yaml -o walk_corrected.csv
channels:
  - {bvh_joint: LeftUpLeg, channel: Yrotation, joint: l_hip_yaw, scale: -1}
  - {bvh_joint: LeftUpLeg, channel: Zrotation, joint: l_hip_roll, scale: -1}
  - {bvh_joint: LeftUpLeg, channel: Xrotation, joint: l_hip_pitch}
  - {bvh_joint: LeftLeg, channel: Xrotation, joint: l_knee}
  - {bvh_joint: LeftFoot, channel: Xrotation, joint: l_ank_pitch, scale: -1}
  - {bvh_joint: LeftFoot, channel: Zrotation, joint: l_ank_roll}
  - {bvh_joint: RightUpLeg, channel: Yrotation, joint: r_hip_yaw, scale: -1}
  - {bvh_joint: RightUpLeg, channel: Zrotation, joint: r_hip_roll, scale: -1}
  - {bvh_joint: RightUpLeg, channel: Xrotation, joint: r_hip_pitch, scale: -1}
  - {bvh_joint: RightLeg, channel: Xrotation, joint: r_knee, scale: -1}
  - {bvh_joint: RightFoot, channel: Xrotation, joint: r_ank_pitch}
  - {bvh_joint: RightFoot, channel: Zrotation, joint: r_ank_roll}
root: {bvh_joint: Hips, axes: [[Zposition, 1], [Xposition, 1], [Yposition, 1]], scale: 0.01}
