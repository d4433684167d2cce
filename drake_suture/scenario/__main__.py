"""``python -m drake_suture.scenario fields``: the markdown table of a scenario's fields."""

import sys

from drake_suture.scenario.config import main

sys.exit(main())
