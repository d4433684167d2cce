# Experiment 2: the stitch moved 7 cm along y, executed from the grasp of exp2.yaml;
# the path is tracked but passes near a singularity (paper Sec. VI).
experiment: 2
start_grasped: true
guidance: false
