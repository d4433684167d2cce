# Experiment 1 (paper Sec. VI): a grasp chosen by eye runs into a joint limit.
name: exp1
stitch:
  p_i: [-0.08, -0.08, -0.106]
  p_e: [0.14, -0.08, -0.106]
  c: [0.03, -0.08, -0.105]
grasp: [0.15, 0.0]
