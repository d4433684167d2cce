"""Simulates a named scenario end to end and writes its figures.

    python sims/suture_sim.py exp3 --out out/exp3 [--scenario-file F] [--meshcat] [--no-guidance] [--override YAML]

The same as ``drake-suture run``: loads the scenario by name (``LoadScenario``: the
shipped ``drake_suture/scenarios.yaml`` or ``--scenario-file``), builds the diagram, simulates,
logs, writes ``summary.json`` and the PNG figures. ``sims/exp{1,2,3}.py`` run one
experiment through :func:`run_experiment`.
"""

import sys

from drake_suture.cli import main


def run_experiment(name: str, args: list) -> int:
    """``drake-suture run NAME ARGS``, writing into ``out/NAME`` unless ``--out`` is given."""
    if "--out" not in args:
        args = [*args, "--out", f"out/{name}"]
    return main(["run", name, *args])


if __name__ == "__main__":
    sys.exit(main(["run", *sys.argv[1:]]))
