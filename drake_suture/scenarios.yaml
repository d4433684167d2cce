# The shipped scenarios, by name: `drake-suture run NAME`, LoadScenario(scenario_name=NAME).
# Every field not given takes its default (docs/scenarios.md's fields table lists them).
# Keys starting with "_" hold shared parts (YAML anchors) and are not scenarios.

_stitch_exp1: &stitch_exp1
  # the stitch of experiments 1 and 3 (world frame, m): insertion, exit, needle centre
  p_i: [-0.08, -0.08, -0.106]
  p_e: [0.14, -0.08, -0.106]
  c: [0.03, -0.08, -0.105]

_executed: &executed
  # experiments 1 and 2 start with the needle in the jaws and the stitch executing
  start_grasped: true
  guidance: false

# Experiment 1 (paper Sec. VI): the stitch executed by CLIK (with joint saturation)
# from the grasp z = [0.15, 0] chosen by eye: it runs into a joint limit.
exp1:
  <<: *executed
  scene:
    stitch: *stitch_exp1
    grasp: [0.15, 0.0]

# Experiment 2 (paper Sec. VI): the same stitch moved 7 cm along y; the grasp meets no
# joint limit but passes near a singularity (the grasp is ours: the paper does not
# state it; it keeps every joint >= 1.5 % of its range from a limit).
exp2:
  <<: *executed
  scene:
    stitch:
      p_i: [-0.08, -0.01, -0.106]
      p_e: [0.14, -0.01, -0.106]
      c: [0.03, -0.01, -0.105]
    grasp: [0.0, -0.31]

# Experiment 3 (paper Sec. VI): the stitch of experiment 1, the grasp optimized from z0;
# the operator reaches for the grasp they would choose by eye while the force cues
# guide them to the optimizer's grasp; the gripper closes, then the stitch runs by CLIK.
exp3:
  start_grasped: false
  guidance: true
  scene:
    stitch: *stitch_exp1
    z0: [0.0, 0.0]
  operator:
    intended_grasp: [0.15, 0.0]
    compliance: 1.0
    reach_duration: 1.5
    start_time: 0.1
  tracker:
    period: 0.033
    position_noise: 0.0002
    rotation_noise: 0.002
    seed: 1
  # The rendered guidance torque is capped at 0.12 N*m (the default 0.3 asks the MTM's
  # wrist pitch and roll motors for 1.06x and 1.05x their maximum efforts, 0.097 and
  # 0.0229 N*m; 0.12 keeps them at 0.92x and 0.92x).
  wrench_limits:
    max_torque: 0.12

# The scene set placed for the dVRK's hardware (docs/experiments.md, "A scene set for the
# hardware"): the paper's stitches, the PSM's RCM moved to where the hardware's joint range
# (psm_joint_limits: dvrk) admits them, found by
# `python sims/scene_search.py --limits dvrk --exp3-margin 0.055 --samples 1500 --seed 11`;
# the stitch timed within the dVRK's joint velocity and acceleration limits.
_dvrk_placement: &dvrk_placement
  rcm_position: [0.1113, 0.0102, -0.1025]
  rcm_rpy_deg: [33.15, -63.91, -154.3]

# Experiment 1 on the hardware: a grasp by eye (towards the tail, the jaws rolled 17 deg from
# normal to the needle's plane) runs the wrist yaw into the dVRK's +80 deg from either of the
# roll's 2-pi-equivalents (normal to the plane, [0.15, 0], the stitch fits after a turn of the roll).
exp1_dvrk:
  <<: *executed
  psm_joint_limits: dvrk
  stitch_timing: velocity_limited
  scene:
    <<: *dvrk_placement
    stitch: *stitch_exp1
    grasp: [0.15, -0.3]

# Experiment 2 on the hardware: the stitch moved 7 cm along y; the grasp (the search's) keeps
# every joint >= 1.5 % of its range from the hardware's limits, its speed peak at the TOV minimum.
exp2_dvrk:
  <<: *executed
  psm_joint_limits: dvrk
  stitch_timing: velocity_limited
  scene:
    <<: *dvrk_placement
    stitch:
      p_i: [-0.08, -0.01, -0.106]
      p_e: [0.14, -0.01, -0.106]
      c: [0.03, -0.01, -0.105]
    grasp: [0.5, 1.2406]

# Experiment 3 on the hardware: the guided grasp from z0 and the stitch (docs/experiments.md
# says how far the simulated run keeps the experiment's point).
exp3_dvrk:
  start_grasped: false
  guidance: true
  psm_joint_limits: dvrk
  stitch_timing: velocity_limited
  scene:
    <<: *dvrk_placement
    stitch: *stitch_exp1
    z0: [0.0, 0.0]
  operator:
    intended_grasp: [0.15, 0.0]
    compliance: 1.0
    reach_duration: 1.5
    start_time: 0.1
  tracker:
    period: 0.033
    position_noise: 0.0002
    rotation_noise: 0.002
    seed: 1
  wrench_limits:
    max_torque: 0.12
