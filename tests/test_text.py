"""The project's text speaks of the project: no word in the package, tests, docs, scripts or
scenarios of the tracker's numbered items, of numbered work periods, of who looked at the code,
or of how a thing came to be: a reader has seen none of them."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Where the text is: the package, the model files' folder, tests, docs, scripts, the README.
PLACES = ["drake_suture", "models", "tests", "docs", "sims", "benchmarks", ".ci", "README.md", "pyproject.toml"]
SUFFIXES = {".py", ".md", ".yaml", ".yml", ".toml", ".dot", ".html", ".js", ".sh", ""}
#: Words of a project's history, not of the project (regular expressions, case-insensitive).
#: Each is spelled with a character class in its first letter so that this file, which the scan
#: skips anyway, never reads as what it looks for.
HISTORY = [
    r"\b[i]ssues?\s*#?\s*\d",          # a tracker's item by number
    r"\(\s*[i]ssues?\s*:",               # a tracker's item as a figure's source
    r"\b[s]essions?\s+\d",              # a work period by number
    r"\bthe [i]ssue'?s\b",               # a tracker's item as the source of a figure
    r"\b[r]eview(s|ed|er|ers)?\b",       # who looked at the code
    r"\b[r]e-?measured\b",               # a figure's past values
    r"\b[u]ntil this was\b",             # how a value came to be
    r"\b[o]ther (engineers|people)'?s?\b",
    r"\b([C]EO|[s]ubagents?)\b",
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
    # the samples are assembled from pieces, for the reason the patterns are spelled as they are
    samples = [" ".join(words) for words in (("see", "is" "sue", "11"), ("(" "is" "sue:", "1", "ms)"), ("in", "ses" "sion", "4"),
                                             ("the", "is" "sue's", "1.9x"), ("after", "a", "re" "view"),
                                             ("re" "-measured",), ("un" "til", "this", "was", "worked", "out"),
                                             ("ot" "her", "engineers'", "runs"), ("a", "sub" "agent"))]
    for pattern, text in zip(HISTORY, samples):
        assert re.search(pattern, text, re.IGNORECASE), pattern
