"""maglev firmware bundle: every target's bundle builds; what it freezes is what the PC runs."""
import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

from maglev.firmware import control
from maglev.firmware.params import TABLE2, axis_spec
from maglev.pil.bundle import MARCH, MODULES, build_bundle, mpy_header
from maglev.config.rigfile import load_rig

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("target", sorted(MARCH))
def test_each_targets_bundle_builds(target, tmp_path):
    r = subprocess.run([sys.executable, "-m", "maglev", "firmware", "bundle", "--target", target, "--out",
                        str(tmp_path)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    info = json.loads((tmp_path / "bundle.json").read_text())
    assert info["target"] == target and info["march"] == MARCH[target]
    for m in MODULES:
        ver, sub, arch = mpy_header((tmp_path / "lib" / "firmware_py" / f"{m}.mpy").read_bytes())
        assert ver == 6 and arch is None   # bytecode only: no native code in the firmware
    main = (tmp_path / "main.py").read_text()
    ast.parse(main)
    assert ("sys.stdin.buffer" in main) == (target != "unix")
    assert "mpremote" in (tmp_path / "README.md").read_text()


def test_the_frozen_config_is_the_experiments_numbers(tmp_path):
    rig = load_rig(None)
    build_bundle("unix", tmp_path, rig, None, 1e-3)
    sys.path.insert(0, str(tmp_path))
    try:
        import maglev_config as cfg
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("maglev_config", None)
    assert cfg.DT == 1e-3
    for law in control.LAWS:
        assert cfg.LAWS[law][0] == axis_spec(law, TABLE2[law], 1e-3)
    assert cfg.CAL == (rig.calibration.offset_v, rig.calibration.gain_v_per_m)
    assert cfg.WINDOW == (rig.safety.h_min_m, rig.safety.h_max_m)
    assert f"{cfg.CHECK:08x}" == json.loads((tmp_path / "bundle.json").read_text())["check"]


def test_the_unix_bundle_loads_on_the_stand_in(runtime, tmp_path):
    from maglev.pil.runtime import standin_command

    build_bundle("unix", tmp_path, load_rig(None), None, 1e-3)
    node, rt = runtime
    code = "import sys, maglev_config\nprint('%08x' % maglev_config.CHECK, sys.implementation._mpy & 0x3ff)"
    r = subprocess.run(standin_command(node, rt, tmp_path, code=[code]), capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    check, abi = r.stdout.split()
    assert check == json.loads((tmp_path / "bundle.json").read_text())["check"]
    assert int(abi) == 6 | 3 << 8    # the .mpy ABI mpy-cross writes (v6.3)


def test_the_stand_in_runtime_is_the_micropython_tests_runtime():
    """tests/pil reuses the npm install of tests/micropython: the same package files."""
    for name in ("package.json", "package-lock.json"):
        assert (ROOT / "tools" / "pil" / "standin" / name).read_bytes() == (ROOT / "tests" / "micropython" / name).read_bytes()
