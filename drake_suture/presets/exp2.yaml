# Experiment 2 (paper Sec. VI): the same stitch moved 7 cm along y; the grasp meets
# no joint limit but passes near a singularity (this grasp is ours: the paper does
# not state it; it keeps every joint >= 1.5 % of its range from a limit).
name: exp2
stitch:
  p_i: [-0.08, -0.01, -0.106]
  p_e: [0.14, -0.01, -0.106]
  c: [0.03, -0.01, -0.105]
grasp: [0.0, -0.31]
