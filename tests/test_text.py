"""The project's text speaks of the project: no word in the package, tests, docs, scripts or
scenarios of issue numbers, sessions, reviews or how a thing came to be."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Where the text is: the package, the model files' folder, tests, docs, scripts, the README.
PLACES = ["drake_suture", "models", "tests", "docs", "sims", "benchmarks", ".ci", "README.md", "pyproject.toml"]
SUFFIXES = {".py", ".md", ".yaml", ".yml", ".toml", ".dot", ".html", ".js", ".sh", ""}
#: Words of a project's history, not of the project (each a regular expression, case-insensitive).
HISTORY = [
    r"\bissues?\s*#?\s*\d",            # "issue 11", "issues 5 and 11"
    r"\bsessions?\s+\d",               # "session 4"
    r"\bthe issue'?s\b",               # "the figure"
    r"\breview(s|ed|er|ers)?\b",       # "a review of ..."
    r"\bre-?measured\b",
    r"\buntil this was\b",
    r"\bother (engineers|people)'?s?\b",
    r"\b(CEO|subagents?)\b",
]


def _files():
    for place in PLACES:
        path = ROOT / place
        if path.is_file():
            yield path
        elif path.is_dir():
            for p in sorted(path.rglob("*")):
                if p.is_file() and p.suffix in SUFFIXES and "__pycache__" not in p.parts:
                    yield p


def test_the_scan_reads_the_tree():
    names = {p.relative_to(ROOT).as_posix() for p in _files()}
    assert {"README.md", "drake_suture/run.py", "drake_suture/scenarios.yaml", "docs/scenarios.md",
            "tests/test_text.py", ".ci/run"} <= names


@pytest.mark.parametrize("pattern", HISTORY)
def test_no_history_in_the_text(pattern):
    rx = re.compile(pattern, re.IGNORECASE)
    hits = []
    for path in _files():
        if path == Path(__file__).resolve():
            continue  # (this file names the patterns)
        for k, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if rx.search(line):
                hits.append(f"{path.relative_to(ROOT)}:{k}: {line.strip()[:100]}")
    assert not hits, "text about the project's history:\n" + "\n".join(hits)


def test_the_patterns_find_what_they_name():
    for pattern, text in zip(HISTORY, ["see issue 11", "in session 4", "the issue's 1.9x", "after a review",
                                       "re-measured", "until this was worked out", "other engineers' runs",
                                       "a subagent"]):
        assert re.search(pattern, text, re.IGNORECASE), pattern
