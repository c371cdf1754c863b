"""maglev.config: a rig or gains file that cannot be used is one clear line (exit status 2 on the
command line), naming the file; what it says is checked for a file that is not UTF-8 text."""
import pytest

import maglev
from maglev.cli import main as cli
from maglev.drivers.rig import RigFileError

LATIN1 = "# r\xe9glage\n[plant]\nmass = 0.02\n".encode("latin-1")   # \xe9 is no UTF-8


def test_a_rig_file_that_is_not_utf8_is_refused_naming_the_byte(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_bytes(LATIN1)
    with pytest.raises(RigFileError, match=rf"rig file {path}: not UTF-8 text \(byte 0xe9 at offset 3\)"):
        maglev.load_rig(path)


def test_a_gains_file_that_is_not_utf8_is_refused_naming_the_byte(tmp_path):
    path = tmp_path / "gains.toml"
    path.write_bytes(LATIN1.replace(b"[plant]\nmass = 0.02", b"[proposed]\nalpha2 = 40.0"))
    with pytest.raises(maglev.UsageError, match=rf"gains file {path}: not UTF-8 text \(byte 0xe9 at offset 3\)"):
        maglev.load_gains(path)


@pytest.mark.parametrize("option, content, needle", [
    ("--rig", LATIN1, "not UTF-8 text"),
    ("--gains", LATIN1, "not UTF-8 text"),
    ("--rig", b"[plant\n", "not valid TOML"),
    ("--gains", b"[proposed]\nalpha2 = 'x'\n", "[proposed]"),
    ("--rig", None, "cannot read it"),
    ("--gains", None, "cannot read it"),
])
def test_the_command_line_refuses_a_bad_file_in_one_line_with_status_2(tmp_path, capsys, option, content, needle):
    path = tmp_path / "f.toml"
    if content is not None:
        path.write_bytes(content)
    out = tmp_path / "out"
    assert cli(["experiment", option, str(path), "--duration", "0.1", "--no-figures", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err and str(path) in err
    assert not out.exists()
