"""Experiment 3 of the paper: python sims/exp3.py [--out DIR] (default out/exp3)."""

import sys

from suture_sim import run_experiment

if __name__ == "__main__":
    sys.exit(run_experiment("exp3", sys.argv[1:]))
