"""Experiment 1 of the paper: python sims/exp1.py [--out DIR] (default out/exp1)."""

import sys

from drake_suture.cli import main

if __name__ == "__main__":
    args = sys.argv[1:]
    if "--out" not in args:
        args += ["--out", "out/exp1"]
    sys.exit(main(["run", "exp1", *args]))
