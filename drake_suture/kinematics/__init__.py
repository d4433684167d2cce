"""The arms' and the needle's kinematics, in NumPy (no Drake systems here).

``spatial`` (poses, twists, the paper's twist order), ``psm`` (the PSM's DH chain, FK,
Jacobian, closed-form IK, joint limits), ``mtm`` (the MTM's chain and its base pose),
``needle`` (the needle arc, the stitch, the grasp manifold) and ``grasp`` (the grasp
cost H over a stitch and its gradient). Each has batched paths and single-pose fast
paths that share their formulas; the systems import only these public names.
"""
