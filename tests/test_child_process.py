"""A vehicle started by the test harness dies with its caller, even a SIGKILLed one."""

import os
import signal
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.slow

CALLER = r'''
from ppg_sitl.testing.sitl_vehicle import SitlVehicle
v = SitlVehicle("--speedup", "1", sim="fake")
print(v.proc.pid, flush=True)
import time; time.sleep(120)
'''


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:  # a zombie is gone for our purpose
        return f.read().split(")")[-1].split()[0] != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux-only")
def test_harness_vehicle_dies_with_sigkilled_caller():
    caller = subprocess.Popen([sys.executable, "-c", CALLER], stdout=subprocess.PIPE, text=True)
    pid = int(caller.stdout.readline())
    assert _alive(pid)
    os.kill(caller.pid, signal.SIGKILL)
    caller.wait()
    deadline = time.monotonic() + 30.0  # a timeout, not a threshold: the signal is immediate
    while _alive(pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _alive(pid), "the vehicle outlived its SIGKILLed caller"
