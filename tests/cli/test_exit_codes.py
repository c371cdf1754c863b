"""Every subcommand refuses every kind of bad input the same way: exit status 2, before anything
starts, with exactly one line on stderr that carries no traceback and no class name.

Each case runs ``python -m maglev ...`` as a subprocess from the repository. Where a case could
start a run if it were not refused, its run is made tiny (--duration 0.05), so that a regression
shows as a wrong status rather than as a long test; the subprocess timeout only guards a hang.
"""
from __future__ import annotations

import ctypes
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
CLASS_NAME = re.compile(r"\w+Error:")
HANG_GUARD_S = 20
PR_CAPBSET_DROP, CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH = 24, 1, 2
PROMPT = re.compile(r"maglev( [a-z]+)*: \S")

SHORT = ["--duration", "0.05"]
EXP = ["experiment", "--no-figures", *SHORT]
RUN = ["run", "--no-rt", "--no-figures", *SHORT]
JIT = ["jitter", "--no-rt", *SHORT]
HIL = ["hil", "serve", "--link", "serial", "--linger", "0"]
ROBOT = ["robot", "--no-figures", "--duration", "0.01"]
BENCH = ["bench", "--no-link", "--repeats", "3", "--realtime-seconds", "0.05"]
SIM = ["--daq", "sim://maglev"]

# Placeholders: {out} a fresh folder, {file} a regular file, {ro} a folder nobody may write in,
# {stale} a folder holding an earlier run's outputs, {rig:NAME} / {gains:NAME} files made below.
RIGS = {"toml": "[daq\n", "nontable": "daq = 5\n", "key": "[daq]\nai_chanel = 1\n",
        "value": "[safety]\nh_min_m = 0.03\nh_max_m = 0.01\n"}
SWEEPS = {"toml": "[sweep\n", "key": "[sweep]\nduraton = 1\n", "value": "[sweep]\nduration = -1\n",
          "draw": "[perturb]\nmass = { pct = 150 }\n", "gain": "[gains.proposed]\nomega1 = [0.5, 2.0]\n",
          "good": "[sweep]\nduration = 0.05\n"}
GAINS = {"toml": "[proposed\n", "nontable": "proposed = 5\n", "key": "[proposed]\nalpha22 = 1.0\n",
         "table": "[pid]\nkp = 1\n", "value": "[proposed]\nalpha2 = \"x\"\n"}

OUT_CASES = [("file", "{file}"), ("proc", "/proc/forbidden"), ("readonly", "{ro}/sub"), ("readonly-dir", "{ro}")]

CASES = []


def case(name, *argv):
    CASES.append(pytest.param(list(argv), id=name))


# The option types and the rig and gains loaders are shared, so every command gets the common kinds
# and one command (the first) each variant.
for cmd, base, extra in (("experiment", EXP, []), ("run", RUN, SIM), ("jitter", JIT, SIM), ("check", ["check"], [])):
    out = ["--out", "{out}"] if cmd != "check" else []
    case(f"{cmd}-unknown-scheme", *base, "--daq", "gopher://x", *out)
    case(f"{cmd}-rig-missing", *base, *(extra or SIM), "--rig", "no-such-rig", *out)
    for r in (RIGS if cmd == "check" else ("toml", "nontable")):
        case(f"{cmd}-rig-{r}", *base, *(extra or SIM), "--rig", "{rig:" + r + "}", *out)
case("check-no-scheme", "check", "--daq", "maglev")
case("check-bad-url-option", "check", "--daq", "sim://maglev?bogus=1")
case("hil-serve-rig-nontable", *HIL, "--rig", "{rig:nontable}")
case("hil-serve-rig-missing", *HIL, "--rig", "no-such-rig")

for cmd, base, extra in (("experiment", EXP, []), ("run", RUN, SIM)):
    for g in (GAINS if cmd == "experiment" else ("toml", "nontable")):
        case(f"{cmd}-gains-{g}", *base, *extra, "--gains", "{gains:" + g + "}", "--out", "{out}")
case("experiment-gains-missing", *EXP, "--gains", "{out}/none.toml", "--out", "{out}")

for cmd, base, extra in (("experiment", EXP, []), ("run", RUN, SIM), ("jitter", JIT, SIM), ("robot", ROBOT, [])):
    for what, path in OUT_CASES:
        case(f"{cmd}-out-{what}", *base, *extra, "--out", path)
case("jitter-sweep-out-file", "jitter", "--sweep", "--spreads", "0", *SHORT, "--out", "{file}")
for what, path in OUT_CASES[:3]:
    case(f"bench-out-{what}", *BENCH, "--out", path + ("" if what == "readonly" else "/x.json"))
case("bench-out-folder", *BENCH, "--out", "{stale}")
# A rig measurement cannot be repeated: it refuses to replace an earlier one without --force.
case("run-out-stale", *RUN, *SIM, "--out", "{stale}")
case("jitter-out-stale", *JIT, *SIM, "--out", "{stale}")

for cmd, base, extra in (("experiment", ["experiment", "--no-figures"], []), ("run", ["run", "--no-rt"], SIM),
                         ("jitter", ["jitter", "--no-rt"], SIM), ("robot", ["robot", "--no-figures"], [])):
    # run streams its log, so any finite length is a run (tests/outputs check its memory); not 0 or inf
    for what, v in ([("huge", "1e9"), ("zero", "0"), ("negative", "-1"), ("nan", "nan"), ("inf", "inf")]
                    if cmd == "experiment" else [("zero", "0"), ("inf", "inf")] if cmd == "run"
                    else [("huge", "1e9"), ("zero", "0")]):
        case(f"{cmd}-duration-{what}", *base, *extra, "--duration", v, "--out", "{out}")
# Under the 1e6 s bound, but a preallocated log of 8e8 rows does not fit
case("experiment-duration-log-too-big", "experiment", "--no-figures", "--duration", "8e5", "--out", "{out}")
case("bench-realtime-seconds-huge", "bench", "--no-link", "--realtime-seconds", "1e9")
for cmd, base in (("experiment", EXP), ("robot", ROBOT), ("jitter-sweep", ["jitter", "--sweep", *SHORT])):
    for what, v in ([("tiny", "1e-9"), ("huge", "10"), ("zero", "0"), ("nan", "nan")] if cmd == "experiment"
                    else [("tiny", "1e-9"), ("huge", "10")]):
        case(f"{cmd}-dt-{what}", *base, "--dt", v, "--out", "{out}")
for what, v in (("tiny", "1e-9"), ("huge", "10")):
    case(f"hil-serve-dt-{what}", *HIL, "--dt", v)

for cmd, base, extra in (("experiment", EXP, []), ("run", RUN, SIM), ("jitter", JIT, SIM), ("robot", ROBOT, [])):
    case(f"{cmd}-seed-negative", *base, *extra, "--seed", "-1", "--out", "{out}")
case("experiment-seed-not-integer", *EXP, "--seed", "1.5", "--out", "{out}")
case("hil-serve-seed-negative", *HIL, "--seed", "-1")
case("jitter-jitter-seed-negative", "jitter", "--sweep", *SHORT, "--jitter-seed", "-1", "--out", "{out}")

for cmd, base in (("run", RUN), ("jitter", JIT), ("check", ["check"])):
    case(f"{cmd}-daq-missing", *base, *(["--out", "{out}"] if cmd != "check" else []))
case("jitter-baseline-with-daq", *JIT, "--baseline", *SIM, "--out", "{out}")
case("bench-repeats", *BENCH, "--repeats", "1")
case("unknown-option", *EXP, "--no-such-option", "--out", "{out}")
case("estimators-duration-tiny", "estimators", "scan", "--duration", "0")
case("estimators-duration-without-stage-2", "estimators", "scan", "--duration", "10")
case("estimators-unknown-case", "estimators", "scan", "--cases", "3")
case("estimators-seed-negative", "estimators", "scan", "--seeds", "-1")
case("plot-not-a-folder", "plot", "{file}")
case("plot-no-metrics", "plot", "{out}")
case("hil-soak-unknown-link", "hil", "soak", "--links", "usb", "--out", "{out}")
PIL = ["pil", "--no-figures", *SHORT]
case("pil-duration-zero", "pil", "--duration", "0", "--out", "{out}")
case("pil-seed-negative", *PIL, "--seed", "-1", "--out", "{out}")
case("pil-unknown-controller", *PIL, "--controller", "pid", "--out", "{out}")
case("pil-all-without-bench", *PIL, "--controller", "all", "--out", "{out}")
case("pil-port-without-target", *PIL, "--port", "/dev/null", "--out", "{out}")
case("pil-target-without-port", *PIL, "--target", "rp2", "--out", "{out}")
case("pil-bench-with-port", "pil", "--bench", "--port", "/dev/null", "--no-upload")
case("pil-no-out", *PIL)
case("pil-rig-missing", *PIL, "--rig", "no-such-rig", "--out", "{out}")
for what, path in OUT_CASES:
    case(f"pil-out-{what}", *PIL, "--out", path)
case("firmware-no-action", "firmware")
case("firmware-bundle-unknown-target", "firmware", "bundle", "--target", "avr", "--out", "{out}")
case("firmware-bundle-dt-huge", "firmware", "bundle", "--target", "unix", "--dt", "10", "--out", "{out}")
case("firmware-bundle-gains-key", "firmware", "bundle", "--target", "unix", "--gains", "{gains:key}", "--out", "{out}")
for what, path in OUT_CASES:
    case(f"firmware-bundle-out-{what}", "firmware", "bundle", "--target", "unix", "--out", path)
# --format: figure formats and mat, one rule for every command that draws
for cmd, base, extra in (("experiment", EXP, []), ("run", RUN, SIM), ("jitter", JIT, SIM), ("robot", ROBOT, [])):
    case(f"{cmd}-format-unknown", *base, *extra, "--format", "png,jpg", "--out", "{out}")
    case(f"{cmd}-format-empty", *base, *extra, "--format", "", "--out", "{out}")
    case(f"{cmd}-no-figures-with-a-figure-format", *base, *extra, "--no-figures", "--format", "svg", "--out", "{out}")
case("jitter-format-mat", "jitter", "--no-rt", *SHORT, *SIM, "--format", "mat", "--out", "{out}")
case("run-format-mat-too-long", "run", "--no-rt", *SIM, "--format", "mat", "--duration", "1e5", "--out", "{out}")
case("plot-format-unknown", "plot", "{out}", "--format", "tiff")
case("hil-serve-baud-zero", *HIL, "--baud", "0")
case("hil-serve-baud-on-a-pty", *HIL, "--baud", "115200")
case("check-url-baud-zero", "check", "--daq", "hil-serial:/nonexistent?baud=0")
case("check-url-baudrate-is-not-an-alias", "check", "--daq", "hil-serial:/nonexistent?baudrate=115200")
case("check-url-port-not-udp-multicast", "check", "--daq", "hil-can:virtual:x?port=43113")
case("hil-serve-port-option-not-udp-multicast", "hil", "serve", "--link", "can", "--port", "virtual:x?port=5")
SWEEP = ["sweep", "--no-progress", "--no-figures"]
for s in (k for k in SWEEPS if k != "good"):
    case(f"sweep-{s}", *SWEEP, "{sweep:" + s + "}", "--out", "{out}")
case("sweep-missing", *SWEEP, "no-such-sweep", "--out", "{out}")
case("sweep-format-unknown", "sweep", "--no-progress", "{sweep:good}", "--format", "png,jpg", "--out", "{out}")
case("sweep-no-figures-with-a-figure-format", *SWEEP, "{sweep:good}", "--format", "svg", "--out", "{out}")
case("sweep-workers-zero", *SWEEP, "{sweep:good}", "--workers", "0", "--out", "{out}")
case("sweep-workers-and-scheduler", *SWEEP, "{sweep:good}", "--workers", "2", "--scheduler", "tcp://127.0.0.1:8786",
     "--out", "{out}")
case("sweep-bad-scheduler", *SWEEP, "{sweep:good}", "--scheduler", "tcp://nowhere", "--out", "{out}")
case("sweep-export-out-of-range", *SWEEP, "{sweep:good}", "--export", "5", "--out", "{out}")
case("sweep-resume-and-export", *SWEEP, "{sweep:good}", "--resume", "--export", "0", "--out", "{out}")
case("sweep-bench-scheduler", *SWEEP, "{sweep:good}", "--bench", "--scheduler", "tcp://127.0.0.1:8786",
     "--out", "{out}")
for what, path in OUT_CASES:
    case(f"sweep-out-{what}", *SWEEP, "{sweep:good}", "--out", path)
# The live stream: its URLs, its options' combinations, and the scope's own options.
for what, url in (("scheme", "tcp://127.0.0.1:9870"), ("no-port", "udp://127.0.0.1"), ("port-zero", "udp://127.0.0.1:0"),
                  ("option", "udp://127.0.0.1:9870?bogus=1"), ("rate", "udp://127.0.0.1:9870?rate=0")):
    case(f"run-tap-{what}", *RUN, *SIM, "--tap", url, "--out", "{out}")
case("run-scope-and-tap", *RUN, *SIM, "--scope", "--tap", "--out", "{out}")
case("run-scope-port-without-scope", *RUN, *SIM, "--scope-port", "9999", "--out", "{out}")
case("run-scope-port-zero", *RUN, *SIM, "--scope", "--scope-port", "0", "--out", "{out}")
case("hil-serve-tap-no-port", *HIL, "--tap", "udp://127.0.0.1")
for what, argv in (("port-zero", ["--port", "0"]), ("port-huge", ["--port", "70000"]), ("fps-zero", ["--fps", "0"]),
                   ("fps-huge", ["--fps", "1000"]), ("window-zero", ["--window", "0"]),
                   ("duration-negative", ["--duration", "-1"]), ("frames-zero", ["--bench", "--frames", "0"])):
    case(f"scope-{what}", "scope", "--offscreen", *argv)
for what, path in OUT_CASES[:3]:
    case(f"scope-screenshot-{what}", "scope", "--offscreen", "--duration", "0.05", "--screenshot",
         path + ("" if what == "readonly" else "/x.png"))


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("exit-codes")
    (root / "file").write_text("not a folder\n")
    for name, text in RIGS.items():
        (root / f"rig-{name}.toml").write_text(text)
    for name, text in GAINS.items():
        (root / f"gains-{name}.toml").write_text(text)
    for name, text in SWEEPS.items():
        (root / f"sweep-{name}.toml").write_text(text)
    stale = root / "stale"
    stale.mkdir()
    (stale / "metrics.json").write_text("{}\n")
    (stale / "proposed.csv").write_text("t [s]\n")
    (stale / "jitter.json").write_text("{}\n")
    ro = root / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    yield {"root": root, "ro": ro}
    ro.chmod(0o755)


def expand(argv, files, out):
    subst = {"{out}": str(out), "{file}": str(files["root"] / "file"), "{ro}": str(files["ro"]),
             "{stale}": str(files["root"] / "stale")}
    subst.update({"{rig:" + n + "}": str(files["root"] / f"rig-{n}.toml") for n in RIGS})
    subst.update({"{gains:" + n + "}": str(files["root"] / f"gains-{n}.toml") for n in GAINS})
    subst.update({"{sweep:" + n + "}": str(files["root"] / f"sweep-{n}.toml") for n in SWEEPS})
    res = []
    for a in argv:
        for k, v in subst.items():
            a = a.replace(k, v)
        res.append(a)
    return res


def without_dac_override():
    """Root writes in a 0555 folder; without CAP_DAC_OVERRIDE (dropped from the bounding set, which
    an exec keeps) it is bound by the mode bits as anyone is."""
    libc = ctypes.CDLL(None, use_errno=True)
    for cap in (CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH):
        if libc.prctl(PR_CAPBSET_DROP, cap, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP)")


@pytest.mark.parametrize("argv", CASES)
def test_bad_input_is_refused_with_status_2_and_one_line(argv, files, tmp_path):
    args = expand(argv, files, tmp_path / "out")
    drop = os.geteuid() == 0 and any(str(files["ro"]) in a for a in args)
    env = {k: v for k, v in os.environ.items() if k != "MAGLEV_TRACEBACK"}
    r = subprocess.run([sys.executable, "-m", "maglev", *args], cwd=REPO, capture_output=True, text=True,
                       stdin=subprocess.DEVNULL, env=env, timeout=HANG_GUARD_S,
                       preexec_fn=without_dac_override if drop else None)
    lines = r.stderr.splitlines()
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1 and PROMPT.match(lines[0]), r.stderr
    assert "Traceback" not in r.stderr and not CLASS_NAME.search(r.stderr), r.stderr
    assert "caused by" not in r.stderr


def test_the_table_covers_every_subcommand():
    from maglev.cli import SUBCOMMANDS
    covered = {p.values[0][0] for p in CASES}
    assert covered == set(SUBCOMMANDS)


@pytest.mark.parametrize("sub", ["run", "jitter", "check"])
def test_help_shows_daq_as_required(sub):
    r = subprocess.run([sys.executable, "-m", "maglev", sub, "--help"], cwd=REPO, capture_output=True,
                       text=True, timeout=HANG_GUARD_S)
    assert r.returncode == 0
    usage = r.stdout.split("\n\n")[0]
    assert "--daq" in usage and "[--daq" not in usage, usage
