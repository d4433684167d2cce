"""Both arms on a 1 ms discrete plant; the PSM tracks a joint path; writes a plot.

    python sims/arms_demo.py --out out/
"""

import sys

from drake_suture.cli import main

if __name__ == "__main__":
    sys.exit(main(["demo", *sys.argv[1:]]))
