import os

os.environ.setdefault("MPLBACKEND", "Agg")
# Subprocesses run the package these tests import (the installed one, whose numba cache
# `drake-suture compile` wrote), not the source tree that `python -m` or `-c` from the clone's root
# would put first on the path: that copy's cache is unwritten, and compiling it (about a minute,
# once per process that meets it first) overran the deadlines of the tests that spawn them.
os.environ.setdefault("PYTHONSAFEPATH", "1")
