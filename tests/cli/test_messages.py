"""maglev.cli: one status per kind of failure, one line per error, and the shared option types."""
from __future__ import annotations

import argparse
import os

import pytest

from maglev import drivers
from maglev.drivers.rig import RigFileError
from maglev.firmware.params import GainError
from maglev import cli, options
from maglev.realtime import rsswatch


def chained(outer, inner):
    try:
        try:
            raise inner
        except BaseException as exc:
            raise outer from exc
    except BaseException as exc:
        return exc


def test_a_cause_already_in_the_message_is_not_repeated():
    inner = drivers.DaqTimeoutError("no answer within 0.5 s")
    exc = chained(RuntimeError(f"stopped after 12 periods: {inner}"), inner)
    assert cli.message_of(exc) == "stopped after 12 periods: no answer within 0.5 s"


def test_a_new_cause_is_added_once_and_class_names_go():
    inner = OSError(28, "No space left on device")
    exc = chained(RuntimeError("proposed stopped at t = 1.000 s: SafetyTrip: h outside the window"), inner)
    text = cli.message_of(exc)
    assert text == "proposed stopped at t = 1.000 s: h outside the window; No space left on device"
    assert "\n" not in cli.message_of(ValueError("two\nlines"))
    assert cli.message_of(MemoryError()) == "out of memory"


@pytest.mark.parametrize("exc, status", [
    (cli.UsageError("x"), 2), (RigFileError("x"), 2), (GainError("x"), 2),
    (drivers.DaqRangeError("AI 0 at 4095"), 1), (drivers.DaqValueError("AO 0: 9 V refused"), 1),
    (drivers.DaqLinkError("peer gone"), 1), (RuntimeError("x"), 1), (OSError("x"), 1),
    (KeyboardInterrupt(), 130),
])
def test_exit_status(exc, status):
    assert cli.exit_status(exc) == status


def test_a_daq_value_error_before_the_run_is_a_usage_error_after_it_a_fault():
    from maglev.errors import refused_before_run
    with pytest.raises(cli.UsageError, match="unknown scheme"):
        with refused_before_run():
            raise drivers.DaqValueError("unknown scheme")
    with pytest.raises(drivers.DaqRangeError):     # an out-of-range input is the rig's, even this early
        with refused_before_run():
            raise drivers.DaqRangeError("AI 0 at 4095")
    assert cli.exit_status(drivers.DaqValueError("AO 0: 9 V refused")) == 1


@pytest.mark.parametrize("kind, good, bad", [
    (options.seed, ("0", "7", str(2**70)), ("-1", "1.5", "x")),
    (options.dt_s, ("1e-6", "0.001", "1"), ("1e-9", "10", "0", "nan", "inf", "x")),
    (options.duration_s, ("0.001", "40", "1e6"), ("0", "-1", "1e9", "nan", "inf", "x")),
    (options.positive_int, ("1", "15"), ("0", "-3", "1.5")),
    (options.daq_url, ("sim://maglev", "comedi:/dev/comedi0", "HIL-SERIAL:/dev/pts/3"), ("gopher://x", "maglev")),
])
def test_option_types(kind, good, bad):
    for text in good:
        kind(text)
    for text in bad:
        with pytest.raises(argparse.ArgumentTypeError):
            kind(text)
    with pytest.raises(cli.UsageError, match=f"--opt {bad[0]}: "):
        options.check(kind, bad[0], "--opt")


def test_an_argparse_refusal_is_one_line_and_status_2(capsys):
    assert cli.main(["robot", "--out", "x", "--seed", "-1"]) == 2
    err = capsys.readouterr().err
    assert err == "maglev robot: argument --seed: must be an integer >= 0, got '-1' (see maglev robot --help)\n"


def test_rsswatch_slope_and_tree():
    assert rsswatch.slope_kib_per_min([(0.0, 100), (60.0, 160), (120.0, 220)]) == pytest.approx(60.0)
    assert rsswatch.slope_kib_per_min([(0.0, 100)]) is None
    assert rsswatch.tree(os.getpid())[0] == os.getpid() and rsswatch.rss_kib(os.getpid()) > 0
