"""``drake-suture bridge``'s bad input: one line naming the parameter and its range, exit 2,
nothing created, before any DDS participant or diagram exists."""

import pytest

pytest.importorskip("cyclonedds", reason="the bridge's tests need the ros2 extra: pip install '.[ros2]'")


from drake_suture.cli import main


@pytest.mark.parametrize("argv, says", [
    (["--domain-id", "300"], "--domain-id must be an integer in [0, 232]"),
    (["--domain-id", "x"], "--domain-id: must be an integer in [0, 232]"),
    (["--arm-names", "a b", "PSM1"], "--arm-names must be two names"),
    (["--mtm", "touch"], "--mtm: invalid choice"),
    (["--mtm", "sim"], "--mtm sim serves nothing without --psm-server"),
    (["--override", "reach_timeout: -1"], "reach_timeout"),
    (["--record", "{out}/r.jsonl"], "is inside --out"),
    (["--record", "{tmp}/no/such/r.jsonl"], "does not exist"),
])
def test_bad_arguments_are_one_line_and_exit_2(tmp_path, capsys, argv, says):
    out = tmp_path / "out"
    argv = [a.format(out=out, tmp=tmp_path) for a in argv]
    try:
        code = main(["bridge", "exp3", "--out", str(out), *argv])
    except SystemExit as stop:  # argparse's own errors
        code = stop.code
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and says in err, err
    assert not out.exists()
