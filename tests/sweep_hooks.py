"""Fault injection for the sweep tests, through ``VRTCOSIM_SWEEP_HOOK=sweep_hooks:<function>``.

The sweep calls a hook after every batch it has written (``info["done"]`` cases so far in this run).
Configured by environment variables, so that a ``vrtcosim`` subprocess can be told what to do:

* ``kill_worker_after``: ``VRT_HOOK_AFTER`` = K, ``VRT_HOOK_PID`` = the pid of a worker process; SIGKILL
  to that process once K cases are done (once).
* ``interrupt_after``: ``VRT_HOOK_AFTER`` = K, ``VRT_HOOK_SIGNAL`` = INT or TERM; that signal to this
  process (the sweep's client) once K cases are done (once).
"""
from __future__ import annotations

import os
import signal

_fired = []


def _due(info) -> bool:
    if _fired or info["done"] < int(os.environ["VRT_HOOK_AFTER"]):
        return False
    _fired.append(info["done"])
    return True


def kill_worker_after(info):
    if _due(info):
        os.kill(int(os.environ["VRT_HOOK_PID"]), signal.SIGKILL)


def interrupt_after(info):
    if _due(info):
        os.kill(os.getpid(), getattr(signal, "SIG" + os.environ.get("VRT_HOOK_SIGNAL", "INT")))
