# Experiment 3: the operator reaches for the grasp they would choose by eye while
# the force cues guide them to the optimizer's grasp; the gripper closes, then the
# stitch runs by CLIK (paper Sec. VI).
experiment: 3
start_grasped: false
guidance: true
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
# 0.0229 N*m; 0.12 keeps them at 0.92x and 0.92x, issue 11).
wrench_limits:
  max_torque: 0.12
