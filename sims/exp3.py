"""Experiment 3 of the paper: python sims/exp3.py [--out DIR] (default out/exp3)."""

import sys

from drake_suture.cli import main

if __name__ == "__main__":
    args = sys.argv[1:]
    if "--out" not in args:
        args += ["--out", "out/exp3"]
    sys.exit(main(["run", "exp3", *args]))
