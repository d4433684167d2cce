"""The sims/ scripts run as documented and print what the runs measured."""

import subprocess
import sys
from pathlib import Path

SIMS = Path(__file__).resolve().parents[1] / "sims"


def test_guided_vs_unguided_prints_both_runs_side_by_side():
    r = subprocess.run([sys.executable, str(SIMS / "guided_vs_unguided.py"), "exp3"], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:4]]
            for line in r.stdout.splitlines() if line.startswith("| ") and not line.startswith("| |")}
    assert rows["outcome"] == ["completed", "joint_limit"]
    assert rows["joints at a limit"] == ["none", "4"]
    guided, unguided = ([float(x) for x in c.strip("[]").split(",")] for c in rows["min joint margin (fraction of range)"])
    assert guided[3] > 0.05 and unguided[3] == 0.0  # joint 4: far from its limit with the guidance, at it without
    assert float(rows["max tip error [mm]"][0]) <= 2.0 < float(rows["max tip error [mm]"][1])


def test_guided_vs_unguided_bad_name_is_one_line_exit_2():
    r = subprocess.run([sys.executable, str(SIMS / "guided_vs_unguided.py"), "nope"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "nope" in r.stderr
