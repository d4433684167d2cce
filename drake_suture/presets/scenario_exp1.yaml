# Experiment 1: the stitch executed by CLIK (with joint saturation) from the grasp
# z = [0.15, 0] chosen by eye; the run starts grasped (paper Sec. VI).
experiment: 1
start_grasped: true
guidance: false
