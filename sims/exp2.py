"""Experiment 2 of the paper: python sims/exp2.py [--out DIR] (default out/exp2)."""

import sys

from drake_suture.cli import main

if __name__ == "__main__":
    args = sys.argv[1:]
    if "--out" not in args:
        args += ["--out", "out/exp2"]
    sys.exit(main(["run", "exp2", *args]))
