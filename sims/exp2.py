"""Experiment 2 of the paper: python sims/exp2.py [--out DIR] (default out/exp2)."""

import sys

from suture_sim import run_experiment

if __name__ == "__main__":
    sys.exit(run_experiment("exp2", sys.argv[1:]))
