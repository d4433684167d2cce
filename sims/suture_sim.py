"""Simulates one of the paper's experiments end to end and writes its figures.

    python sims/suture_sim.py exp3 --out out/exp3 [--meshcat] [--no-guidance] [--override YAML]

The same as ``drake-suture run``: loads the experiment's scenario preset
(``drake_suture/presets/scenario_exp{k}.yaml``), builds the diagram, simulates,
logs, writes ``summary.json`` and the PNG figures.
"""

import sys

from drake_suture.cli import main

if __name__ == "__main__":
    sys.exit(main(["run", *sys.argv[1:]]))
