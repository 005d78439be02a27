"""The one interface every unit of a system implements.

An FMU unit (fmpy's C functions), a plain-Python unit (tests), a unit in a
child process (isolation) and a hardware unit (a real rig behind a serial/UDP
link) all look the same to the algorithms in this package: they see only
:class:`Unit`.  Values are exchanged in batches, in an order fixed once by
:meth:`Unit.bind`, so the per-step path does no name look-ups.

Time is integer nanoseconds (``t_ns``, ``h_ns``) everywhere in the master; a
unit converts to seconds only at its own boundary (FMI wants doubles).
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, Callable, Dict, Optional, Sequence, Tuple

from vrtcosim.errors import VrtcosimError

NS = 1_000_000_000  # nanoseconds per second


def to_ns(seconds: float) -> int:
    """Seconds -> integer nanoseconds, rounded to the nearest ns."""
    return int(round(float(seconds) * NS))


@dataclass(frozen=True)
class VarInfo:
    name: str
    type: str  # "Real" | "Integer" | "Boolean" | "String"
    causality: str  # "parameter" | "calculatedParameter" | "input" | "output" | "local" | "independent"
    unit: str = ""
    description: str = ""
    start: Any = None
    depends: Optional[Tuple[str, ...]] = None  # outputs: direct-feedthrough inputs; None = unknown (= all inputs)


class UnitError(VrtcosimError, RuntimeError):
    """A unit failed.  The message names the unit, the call and the time.

    ``fatal`` is True when the unit may not be called again (FMI fmi2Fatal, a
    crashed child process, a dead hardware link): the master then only frees
    what it safely can.
    """

    def __init__(self, unit: str, call: str, t: Optional[float], detail: str, fatal: bool = False):
        self.unit, self.call, self.t, self.detail, self.fatal = unit, call, t, detail, fatal
        where = f" at t={t:.9g} s" if t is not None else ""
        super().__init__(f"unit '{unit}': {call} failed{where}: {detail}")


@dataclass
class CApi:
    """Raw C entry points of a unit whose bound values are all Reals (FMI 2.0 CS).

    A unit that returns one from :meth:`Unit.c_api` lets the master call
    ``set_real(component, in_vr, len(in_buf), in_buf)``,
    ``do_step(component, t_s, h_s, 0)`` and
    ``get_real(component, out_vr, len(out_buf), out_buf)`` directly, and read
    and write the ctypes arrays ``in_buf``/``out_buf`` in place (no copies,
    no Python wrappers).  Each returns an fmi2Status int; a status > 1
    (Discard, Error, Fatal) is turned into an exception by
    ``error(call, status, t_ns)`` (which returns the UnitError to raise and
    marks the unit fatal when it must not be called again).
    """

    component: Any
    set_real: Callable
    do_step: Callable
    get_real: Callable
    in_vr: Any
    in_buf: Any
    out_vr: Any
    out_buf: Any
    error: Callable[..., "UnitError"]


class Unit(ABC):
    """A co-simulation unit.  Lifecycle, in order:

    ``variables()`` (any time) -> ``setup(params, start_ns, stop_ns)`` ->
    ``bind(inputs, outputs)`` -> ``set_inputs``/``get_outputs`` during
    initialization -> ``exit_initialization()`` -> repeated
    ``set_inputs(values)``, ``step(t_ns, h_ns)``, ``get_outputs()`` ->
    ``terminate()`` -> ``free()`` (``free`` must be safe to call at any point,
    also after a failure, and more than once).
    """

    name: str
    #: the unit needs wall-clock pacing (hardware); the master then runs in real time
    real_time: bool = False
    #: where the unit sends its log messages as they happen: ``sink(unit_name, status, text)``
    #: (status: the fmi2Status number, 1 = warning); ``None``: kept in the unit only.  The
    #: master sets it with :meth:`set_message_sink`; a unit that logs nothing ignores it.
    message_sink: Optional[Callable[[str, int, str], None]] = None

    def set_message_sink(self, sink: Optional[Callable[[str, int, str], None]]) -> None:
        """Send this unit's log messages to ``sink`` as they happen (``None``: stop)."""
        self.message_sink = sink

    @abstractmethod
    def variables(self) -> Dict[str, VarInfo]:
        ...

    @abstractmethod
    def setup(self, params: Dict[str, Any], start_ns: int, stop_ns: Optional[int]) -> None:
        """Instantiate, set parameters, enter initialization mode."""

    @abstractmethod
    def bind(self, inputs: Sequence[str], outputs: Sequence[str]) -> None:
        """Fix the order of the values passed to set_inputs / returned by get_outputs."""

    @abstractmethod
    def set_inputs(self, values: Sequence[float]) -> None:
        ...

    @abstractmethod
    def get_outputs(self) -> Sequence[float]:
        ...

    @abstractmethod
    def exit_initialization(self) -> None:
        ...

    @abstractmethod
    def step(self, t_ns: int, h_ns: int) -> None:
        """Advance from t to t+h.  Raise UnitError on failure."""

    def terminate(self) -> None:
        pass

    def free(self) -> None:
        pass

    def safe_state(self) -> None:
        """Put real hardware into a safe state (e.g. zero thrust).  No-op for simulations."""

    # optional capabilities
    #: True once the unit may not be called again (fmi2Fatal, dead child, dead link)
    fatal: bool = False

    def c_api(self) -> Optional[CApi]:
        """Raw C entry points for the master's hot path, or None (then set_inputs/step/get_outputs are used).

        Valid after :meth:`bind`.  Values set in ``in_buf`` and read from
        ``out_buf`` are the bound inputs/outputs in bind order.
        """
        return None

    def set_value(self, name: str, value: Any) -> None:
        """Set one parameter or input by name outside the hot path (optional)."""
        raise NotImplementedError(f"unit '{self.name}' cannot set '{name}' by name")

    def reset(self) -> None:
        """Back to the state right after setup() (initialization mode, same parameters), if cheap."""
        raise NotImplementedError(f"unit '{self.name}' cannot reset")

    # ---- state save/restore (algorithms with ``needs_state``, such as fixed-point, require it)
    @property
    def can_save_state(self) -> bool:
        """Whether :meth:`get_state`/:meth:`set_state` work (default: a kind that overrides both)."""
        cls = type(self)
        return cls.get_state is not Unit.get_state and cls.set_state is not Unit.set_state

    def get_state(self) -> Any:
        """A snapshot of everything the unit's future depends on (restore it with :meth:`set_state`)."""
        raise NotImplementedError(f"unit '{self.name}' cannot save its state")

    def set_state(self, state: Any) -> None:
        """Back to a snapshot taken by :meth:`get_state` (the snapshot stays valid: restore it again)."""
        raise NotImplementedError(f"unit '{self.name}' cannot restore its state")

    def free_state(self, state: Any) -> None:
        """Release a snapshot (FMU states hold memory inside the FMU); no-op by default."""

    def provenance(self) -> Dict[str, Any]:
        """What to record about this unit in the results' sidecar JSON."""
        return {"kind": type(self).__name__}
