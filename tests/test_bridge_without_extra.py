"""The base install without the ros2 extra: ``drake-suture bridge`` says which extra to install
(one line, exit 2, nothing created); the rest of the package does not import cyclonedds."""

import sys

from drake_suture.cli import main


def test_the_bridge_without_cyclonedds_names_the_extra(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "cyclonedds", None)  # (importing it raises ImportError)
    out = tmp_path / "out"
    code = main(["bridge", "exp3", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "pip install 'drake_suture[ros2]'" in err, err
    assert not out.exists()


def test_run_and_the_diagram_do_not_import_the_bridge():
    import subprocess

    code = ("import sys; import drake_suture.run, drake_suture.cli, drake_suture.diagram; "
            "print(any(m.startswith(('cyclonedds', 'drake_suture.bridge')) for m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.stdout.strip() == "False", r.stderr
