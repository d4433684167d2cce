"""Experiment 1 of the paper: python sims/exp1.py [--out DIR] (default out/exp1)."""

import sys

from suture_sim import run_experiment

if __name__ == "__main__":
    sys.exit(run_experiment("exp1", sys.argv[1:]))
