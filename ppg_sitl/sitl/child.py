"""Starting a vehicle as a child process that dies with its parent.

A vehicle started by ``fly``, by the pytest fixture or by the test harness
must not outlive its caller, even when the caller is SIGKILLed (an
interrupted CI job, a campaign worker that crashed).  On Linux the child is
launched through a short wrapper that sets PR_SET_PDEATHSIG (SIGTERM when the
thread that started it dies) and then execs the real command line; a wrapper,
not subprocess's ``preexec_fn``, which is unsafe in a threaded caller.  A
parent that died before the prctl call is caught by comparing the parent pid
with the one passed in the environment.
"""

from __future__ import annotations

import os
import sys

_PDEATHSIG_EXEC = ("import ctypes, os, signal, sys\n"
                   "try:\n"
                   "    ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGTERM)\n"
                   "except Exception:\n"
                   "    pass\n"
                   "if str(os.getppid()) != os.environ.pop('PPG_SITL_PARENT_PID', str(os.getppid())):\n"
                   "    sys.exit(1)\n"
                   "os.execv(sys.executable, [sys.executable] + sys.argv[1:])\n")


def child_launch(cmd: list[str], env: dict[str, str] | None = None) -> tuple[list[str], dict[str, str]]:
    """The argv and environment that start ``cmd`` (``[sys.executable, ...]``) tied to this process.

    :param cmd: the command line; its first element must be ``sys.executable``
    :param env: the child's environment (default: a copy of ``os.environ``)
    :returns: (argv for ``subprocess.Popen``, environment); off Linux ``cmd`` unchanged
    """
    env = dict(os.environ if env is None else env)
    env.setdefault("MAVLINK20", "1")
    if not sys.platform.startswith("linux") or not cmd or cmd[0] != sys.executable:
        return list(cmd), env
    env["PPG_SITL_PARENT_PID"] = str(os.getpid())
    return [sys.executable, "-c", _PDEATHSIG_EXEC, *cmd[1:]], env
