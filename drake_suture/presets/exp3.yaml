# Experiment 3 (paper Sec. VI): the stitch of experiment 1; the grasp is optimized
# from z0 and the operator is guided to it.
name: exp3
stitch:
  p_i: [-0.08, -0.08, -0.106]
  p_e: [0.14, -0.08, -0.106]
  c: [0.03, -0.08, -0.105]
z0: [0.0, 0.0]
