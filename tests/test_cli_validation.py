"""Bad command-line input: one line on stderr and exit code 2, for every verb and option.

The four cases of issue 9 section 3 (and a few more) run the real ``ppg-sitl`` in a subprocess;
the full matrix of options runs ``ppg_sitl.cli.main`` in-process (same parser, same exit path).
"""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from ppg_sitl.cli import main
from ppg_sitl.testing.fakesim import FAKE

RUN = ["run", "--no-tlog", "--gcs-port", "0", "--api-port", "0", "--no-autopilot", "--speedup", "max",
       "--duration", "0.05"]

LOG_RECORD = re.compile(r"^\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d+ [A-Z]+ ")


def _one_error_line(err: str, verb: str) -> None:
    """One error line besides the log records (``2026-01-01 12:00:00,000 LEVEL ...``: the stand-in
    sim warns about the sensor settings it lacks)."""
    lines = [ln for ln in err.splitlines() if ln.strip() and not LOG_RECORD.match(ln)]
    assert len(lines) == 1, err
    assert lines[0].startswith(f"ppg-sitl {verb}: error: ") or lines[0].startswith("ppg-sitl: error: "), err
    assert "Traceback" not in err


@pytest.mark.parametrize("extra", [
    ["--duration", "nan"],
    ["--duration", "-5"],
    ["--start-agl", "nan"],
    ["--start-agl", "-50"],
    ["--home", "47,8,nan"],
    ["--param", "SIM_WIND_SPD=1e30"],
    ["--param", "NO_SUCH_PARAM=1"],
    ["--log-dir", "/nonexistent/dir", "--truth-log"],
])
def test_run_subprocess_rejects(extra):
    args = [a for a in RUN if a != "--no-tlog"] if "--log-dir" in extra else list(RUN)
    if "--duration" in extra:
        i = args.index("--duration")
        del args[i:i + 2]
    r = subprocess.run([sys.executable, "-m", "ppg_sitl.cli", *args, "--sim", FAKE, *extra],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    _one_error_line(r.stderr, "run")


def test_run_subprocess_good_input_runs():
    r = subprocess.run([sys.executable, "-m", "ppg_sitl.cli", *RUN, "--sim", FAKE, "--start-agl", "50"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "stopped at t=0.050" in r.stderr


# verb, option, values that must be refused (one line, exit 2), and the rest of a valid command line
RUN_OPTS = [
    ("--duration", ["nan", "inf", "-5", "0", "1e300", "abc"]),
    ("--start-agl", ["nan", "inf", "-50", "0", "1e300", "abc"]),
    ("--speedup", ["nan", "-1", "0", "1e300", "abc"]),
    ("--seed", ["-1", "nan", "1.5", "1" + "0" * 30]),
    ("--instance", ["-1", "251", "nan", "1e3"]),
    ("--gcs-port", ["-1", "65536", "nan", "x"]),
    ("--api-port", ["-1", "65536", "inf"]),
    ("--mav-type", ["-1", "256", "nan"]),
    ("--home", ["nan,8,400", "47,inf,400", "91,8,400", "47,181,400", "47,8,1e300", "47,8", "a,b,c",
                "47,8,400,nan"]),
    ("--out", ["127.0.0.1:0", "127.0.0.1:65536", "host:x", ""]),
    ("--param", ["X", "=1", "SIM_WIND_SPD=nan", "SIM_WIND_SPD=inf", "SIM_WIND_SPD=", "A" * 17 + "=1"]),
    ("--sim", ["not a module", "mod:1bad"]),
    ("--autopilot", ["x y", "mod:x-y", ":f"]),
]
OTHER = [
    (["trim"], "--airspeed", ["nan", "inf", "-3", "0", "1e300"]),
    (["trim"], "--forward-speed", ["nan", "-3", "0", "1e300"]),
    (["trim"], "--delta-r", ["nan", "inf", "2", "-1e300"]),
    (["trim"], "--alt", ["nan", "inf", "-1e300", "1e300"]),
    (["simulate", "--out", "/dev/null"], "--duration", ["nan", "inf", "-5", "0", "1e300"]),
    (["simulate", "--out", "/dev/null"], "--rate", ["nan", "-5", "0", "1e300"]),
    (["simulate", "--out", "/dev/null"], "--alt", ["nan", "inf", "1e300"]),
    (["calibrate"], "--max-nfev", ["nan", "-1", "0", "1e30", "1.5"]),
    (["mode-map", "--print"], "--mav-type", ["nan", "-1", "256"]),
]
CASES = ([(RUN, opt, v) for opt, vals in RUN_OPTS for v in vals]
         + [(pre, opt, v) for pre, opt, vals in OTHER for v in vals])


@pytest.mark.parametrize("pre,opt,value", CASES, ids=[f"{c[0][0]}{c[1]}={c[2][:12]}" for c in CASES])
def test_every_numeric_option_refused(pre, opt, value, capsys):
    argv = list(pre)
    if opt in argv:
        i = argv.index(opt)
        del argv[i:i + 2]
    argv += ["--sim", FAKE] if pre is RUN else []
    argv += [f"{opt}={value}"]
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    _one_error_line(capsys.readouterr().err, argv[0])


@pytest.mark.parametrize("extra", [
    ["--log-dir", "/nonexistent/dir"],
    ["--home", "47,8,19990", "--start-agl", "100"],
    ["--signing-key", " "],
    ["--sim", "no_such_module_xyz:create_sim"],
    ["--sim", "ppg_sitl.testing.fakesim:no_such_factory"],
])
def test_run_errors_after_parsing(extra, capsys):
    argv = [a for a in RUN if a != "--no-tlog"] if "--log-dir" in extra else list(RUN)
    if "--sim" not in extra:
        argv += ["--sim", FAKE]
    assert main(argv + extra) == 2
    _one_error_line(capsys.readouterr().err, "run")


def test_autopilot_factory_that_is_missing(capsys):
    argv = [a for a in RUN if a != "--no-autopilot"] + ["--sim", FAKE, "--autopilot", "no_such_ap_xyz:make"]
    assert main(argv) == 2
    _one_error_line(capsys.readouterr().err, "run")
