"""drake_suture: haptic-guided shared control of needle grasping for the dVRK, on Drake."""

__version__ = "0.1.0"
