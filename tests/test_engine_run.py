"""The run object: a signal while a failure is cleaned up does not cut the cleanup short."""
from __future__ import annotations

import os
import signal

import pytest

from vrtcosim.engine.execution import Execution
from vrtcosim.system import System
from vrtcosim.units.api import Unit, UnitError, VarInfo


class Failing(Unit):
    """``fail``: fails at its second step; ``kill``: its terminate() sends this process SIGTERM."""

    calls: list = []

    def __init__(self, name, fail=False, kill=False):
        self.name, self.fail, self.kill = name, fail, kill

    def variables(self):
        return {"y": VarInfo("y", "Real", "output", "1", depends=())}

    def setup(self, params, start_ns, stop_ns):
        self.n = 0

    def bind(self, inputs, outputs):
        pass

    def set_inputs(self, values):
        pass

    def get_outputs(self):
        return [float(self.n)]

    def exit_initialization(self):
        pass

    def step(self, t_ns, h_ns):
        self.n += 1
        if self.fail and self.n == 2:
            raise UnitError(self.name, "step", t_ns / 1e9, "broken on purpose")

    def terminate(self):
        Failing.calls.append((self.name, "terminate"))
        if self.kill:
            os.kill(os.getpid(), signal.SIGTERM)

    def free(self):
        Failing.calls.append((self.name, "free"))


def test_a_signal_during_the_cleanup_of_a_failure_is_noted_not_raised():
    Failing.calls = []
    s = System("fail")
    s.add_unit("a", factory=lambda name: Failing(name, fail=True))
    s.add_unit("b", factory=lambda name: Failing(name, kill=True))
    before = signal.getsignal(signal.SIGTERM)
    ex = Execution(s, stop=0.01, step=0.001)
    with pytest.raises(UnitError, match="broken on purpose"):
        ex.run()
    assert ex.outcome == "failed" and ex.message.endswith("broken on purpose")
    # b's terminate sent SIGTERM; every unit was still freed after it, and the failure stays the outcome
    assert Failing.calls == [("b", "terminate"), ("a", "free"), ("b", "free")]
    assert signal.getsignal(signal.SIGTERM) == before  # the handler is restored
