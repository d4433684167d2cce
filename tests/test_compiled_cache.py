"""numba's cache files of a compiled module are dropped when a file it is built from changes."""

from drake_suture._compiled_cache import drop_stale


def test_cache_files_go_when_a_dependency_changes_and_stay_otherwise(tmp_path):
    module, dependency = tmp_path / "law.py", tmp_path / "chain.py"
    module.write_text("x = 1\n")
    dependency.write_text("y = 1\n")
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    index, code, other = cache / "law.step-10.py311.nbi", cache / "law.step-10.py311.1.nbc", cache / "chain.f-3.py311.nbi"
    for f in (index, code, other):
        f.write_text("cached")
    drop_stale(str(module), (str(dependency),))  # no record of the dependency: the cache cannot be trusted
    assert not index.exists() and not code.exists() and other.exists()
    index.write_text("cached")
    code.write_text("cached")
    drop_stale(str(module), (str(dependency),))  # unchanged: kept
    assert index.exists() and code.exists()
    dependency.write_text("y = 2\n")
    drop_stale(str(module), (str(dependency),))  # changed: dropped, the other module's files kept
    assert not index.exists() and not code.exists() and other.exists()
