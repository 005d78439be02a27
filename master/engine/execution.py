"""The run of a system: instantiate, initialize, step through the algorithm, record, clean up.

``simulate(system)`` and the CLI are thin over two objects: :func:`~vrtcosim.engine.bind.bind`
checks the system (a :class:`~vrtcosim.engine.bind.BoundSystem`, nothing runs) and
:class:`Execution` owns the lifecycle.  More: docs/internals.md, section
``vrtcosim.engine.execution``.
"""
from __future__ import annotations

import gc
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from vrtcosim.engine.algorithms import Algorithm, make_algorithm  # noqa: F401 - re-exported
from vrtcosim.engine.bind import (  # noqa: F401 - re-exported: the names of the flat layout
    DEFAULT_INTERVAL,
    BoundSystem,
    Manipulator,
    UnitBinding,
    algorithm_of,
    bind,
    make_units,
    time_grid,
)
from vrtcosim.engine.graph import dependency_order  # noqa: F401 - re-exported
from vrtcosim.engine.initial import base_inputs, instantiate, propagate
from vrtcosim.engine.pacing import Pacer
from vrtcosim.engine.plan import StepPlan
from vrtcosim.engine.provenance import cleanup_error, read_parameters, run_provenance
from vrtcosim.engine.recording import CsvWriter, Sidecar, check_run_output, sidecar_path, to_structured
from vrtcosim.engine.result import Result
from vrtcosim.system import Experiment, System, SystemError_
from vrtcosim.units.api import NS, Unit, UnitError


class Interrupted(KeyboardInterrupt):
    """Ctrl-C stopped the run at the end of a step; ``.result`` holds the rows so far."""

    def __init__(self, message: str, result=None):
        super().__init__(message)
        self.result = result


class Terminated(Interrupted):
    """SIGTERM or SIGHUP stopped the run (handled like Ctrl-C); ``.signum`` is the signal."""

    def __init__(self, message: str, result=None, signum: int = signal.SIGTERM):
        super().__init__(message, result)
        self.signum = signum


#: signals handled like Ctrl-C: flag -> (signal, outcome)
_SIGNALS = {1: ("SIGINT", "interrupted"), 3: ("SIGTERM", "terminated"), 4: ("SIGHUP", "terminated")}
_FLAG_OF = {signal.SIGINT: 1, signal.SIGTERM: 3, signal.SIGHUP: 4}
#: the grid and selection of the bound system, mirrored on the run (read by callers and observers)
_MIRRORED = ("start", "stop", "step_size", "start_ns", "stop_ns", "h_ns", "K", "order", "record", "interval",
             "n_rec", "connections", "manipulators", "loops")


class MessageEcho:
    """The units' message sink of a run with ``log``: an FMU's warnings shown as they come.

    The first :attr:`MAX_ECHO` per unit are shown (all are counted in the unit).  Errors are not
    echoed: they end the run, and the UnitError carries their text.
    """

    MAX_ECHO = 10

    def __init__(self, log: Callable[[str], None]):
        self.log = log
        self.shown: Dict[str, int] = {}

    def __call__(self, unit: str, status: int, text: str) -> None:
        if status != 1:
            return
        n = self.shown[unit] = self.shown.get(unit, 0) + 1
        if n <= self.MAX_ECHO:
            self.log(f"{unit}: FMU warning: {' '.join(text.split())}")
        elif n == self.MAX_ECHO + 1:
            self.log(f"{unit}: further FMU messages not shown (counted in the sidecar JSON)")


def progress_bar(total: int, desc: str):
    """A tqdm bar on stderr (shown after 1 s), or None without tqdm."""
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        return None
    return tqdm(total=total, unit="step", unit_scale=True, delay=1.0, mininterval=0.5, leave=False, desc=desc,
                file=sys.stderr)


def cleanup_calls(units: Dict[str, Unit], calls: Sequence[str], errors_out: List[Dict[str, Any]],
                  skip: Optional[str] = None) -> List[BaseException]:
    """Call ``safe_state``/``terminate``/``free`` on every unit; each error recorded in ``errors_out``, none raised.

    FMI 2.0: after an error (the unit ``skip``) only free; after fatal nothing.
    """
    errors: List[BaseException] = []
    for call in calls:
        for name, unit in units.items():
            fatal = getattr(unit, "fatal", False)
            if (call == "safe_state" and fatal) or (call == "terminate" and (fatal or name == skip)):
                continue
            try:
                getattr(unit, call)()
            except Exception as e:  # noqa: BLE001 - recorded in the sidecar's cleanup_errors
                errors.append(e)
                errors_out.append(cleanup_error(name, call, e))
    return errors


def flush_after_failure(writer: CsvWriter, rows: List[tuple], errors_out: List[Dict[str, Any]]) -> None:
    """Write ``rows`` (recorded, not yet written) and close; what fails goes to ``errors_out``."""
    try:
        writer.add(rows)
        writer.close()
    except Exception as e:  # noqa: BLE001 - the write error itself is the run's message
        errors_out.append(cleanup_error(None, f"write {writer.path}", e))
        try:
            writer.close()  # releases the file (its flush failed above)
        except OSError as e2:
            errors_out.append(cleanup_error(None, f"close {writer.path}", e2))


def outcome_of(flag: int, t: float) -> Tuple[str, Optional[str]]:
    """(outcome, message) of a loop that ended with ``flag`` at ``t`` [s]."""
    if flag in _SIGNALS:
        sig, outcome = _SIGNALS[flag]
        return outcome, f"{outcome} by {sig} at t={t:.9g} s"
    if flag == 2:
        return "stopped", f"stopped by a callback at t={t:.9g} s"
    return "completed", None


class Execution:
    """One run of a system: bind, set up, initialize, step, record, free.

    Construction binds (:func:`~vrtcosim.engine.bind.bind`: unknown names with suggestions, types,
    causalities, units, algebraic loops, the time grid, the algorithm's capabilities) and creates
    the unit objects (child processes for isolated units, nothing instantiated yet).
    :meth:`initialize` instantiates; :meth:`run` steps to the stop time; :meth:`close` frees
    (``with Execution(...) as ex: ex.run()``; step by step: :meth:`initialize`, :meth:`begin`, :meth:`advance`).

    Public results: ``rows`` (recorded so far), ``result`` (structured array), ``outcome``, ``message``,
    ``statistics`` (what the algorithm counted), ``cleanup_errors``, ``wall_time``, ``loop_wall``/``loop_cpu``,
    ``realtime_summary``, ``bound`` (the :class:`BoundSystem`).  ``units``: ready Unit objects by name.
    """

    def __init__(self, system: System, *, fmu_dir=None, stop: Optional[float] = None, step: Optional[float] = None,
                 start: Optional[float] = None, algorithm=None, order: Optional[Sequence[str]] = None,
                 record: Optional[Sequence[str]] = None, interval: Optional[float] = None, output=None,
                 callbacks: Sequence[Callable] = (),
                 observers: Sequence[Any] = (), manipulators: Sequence[Manipulator] = (),
                 real_time: bool = False, rtf: float = 1.0, pacer=None, isolate: bool = False,
                 progress: bool = False, units: Optional[Dict[str, Unit]] = None,
                 handle_sigint: bool = True, timeout: Optional[float] = None, log: Optional[Callable] = None,
                 extra_provenance: Optional[Dict[str, Any]] = None, keep_units: bool = False,
                 inputs: Sequence[Any] = (), phase_hook: Optional[Callable[[str], None]] = None):
        self.system = system
        ex = system.experiment or Experiment()
        #: the Algorithm object that steps this run (its options included); ``algorithm`` is its name
        self.master_algorithm, self.algorithm_source = algorithm_of(ex, algorithm)
        self.algorithm = self.master_algorithm.name
        self.rtf = float(rtf)
        if not (self.rtf > 0 and math.isfinite(self.rtf)):
            raise SystemError_(f"real-time factor {self.rtf!r} must be > 0")
        start, stop, step = (ex.start if start is None else start), (ex.stop if stop is None else stop), \
            (ex.step if step is None else step)
        time_grid(float(start), float(stop), float(step))  # refused before any unit is made
        self.fmu_dir = fmu_dir
        self.output = None if output is None else Path(output)
        self.callbacks = list(callbacks)
        self.observers = list(observers)
        self.pacer = pacer
        self.progress = progress
        self.handle_sigint = handle_sigint
        self.log = log
        self.extra_provenance = dict(extra_provenance or {})
        self.keep_units = bool(keep_units)
        #: files the run reads (system file, parameter file): never its output
        self.inputs = [Path(i) for i in inputs if i is not None]
        #: called with the name of each phase of :meth:`run` ('open-output', 'initialize', 'loop', 'finish')
        self.phase_hook = phase_hook
        self.phase = "set-up"
        #: what the algorithm counted (fixed-point: steps, iterations, max_iterations, initial_iterations)
        self.statistics: Dict[str, Any] = {}
        self.cleanup_errors: List[Dict[str, Any]] = []
        self.outcome, self.message, self.result = "created", None, None  # result: a structured array
        #: wall time of the run, and wall and CPU time of its stepping loop alone [s]; real-time statistics
        self.wall_time = self.loop_wall = self.loop_cpu = self.realtime_summary = None
        #: the results CSV being written (``None`` without ``output``, or before :meth:`run` opens it)
        self.writer: Optional[CsvWriter] = None
        self.k = 0
        self._rows: List[tuple] = []
        self._emitted = 0
        self._sidecar: Optional[Sidecar] = None
        self._pacer = None
        self._loop: Optional[tuple] = None
        self._in_loop = self._reset_pending = self._initialized = self._closed = self._cleaned = False
        self._t_start_wall: Optional[float] = None
        self._params_read: Optional[Dict[str, Dict[str, Any]]] = None
        self._overrides: Dict[Tuple[str, Any], Any] = {}
        self._flag = [0]
        self._base_inputs: Dict[Tuple[str, int], Any] = {}
        made = make_units(system, units, fmu_dir, isolate, timeout, MessageEcho(log) if log is not None else None)
        self._made = made
        try:
            self.bound: BoundSystem = bind(system, made, start=start, stop=stop, step=step,
                                           algorithm=self.master_algorithm, order=order, record=record,
                                           interval=interval, manipulators=manipulators, real_time=real_time)
        except BaseException:
            self._free_units()
            raise
        self.bound.algorithm_source = self.algorithm_source
        self.real_time = self.bound.real_time
        self._mirror()

    def _mirror(self):
        for name in _MIRRORED:
            setattr(self, name, getattr(self.bound, name))

    # -------------------------------------------------------------- access
    @property
    def rows(self) -> List[tuple]:
        """The rows recorded so far, ``(t_s, *values)`` in the order of ``["time"] + record``."""
        return self._rows

    @property
    def units(self) -> Dict[str, Unit]:
        return dict(self._made)

    def time(self) -> float:
        """Simulation time reached [s]."""
        return (self.bound.start_ns + self.k * self.bound.h_ns) / NS

    def reader(self, path: str) -> Callable[[], float]:
        """A fast zero-argument function returning the current value of a bound variable."""
        return self.bound.reader(path)

    def value(self, path: str) -> float:
        return self.reader(path)()

    # ------------------------------------------------------------ lifecycle
    def initialize(self) -> None:
        """Set up every unit, propagate initial values, exit initialization."""
        if self._initialized:
            return
        b = self.bound
        self.outcome = "initializing"
        try:
            instantiate(b, again=self._reset_pending)
            self._base_inputs = base_inputs(b)
            propagate(b, self._base_inputs, self.statistics)
            for n, p in b.units.items():
                p.unit.exit_initialization()
            propagate(b, self._base_inputs, self.statistics)
            if b.algorithm.needs_state:
                b.check_state_units()  # a Python unit's model exists from exit_initialization on
        except BaseException as e:
            self._fail_cleanup(e)
            raise
        self._reset_pending = False
        self._initialized = True
        self.outcome = "initialized"

    def plan(self) -> StepPlan:
        """The step plan of this run (after :meth:`initialize`): what the algorithm's loop steps over."""
        pace = self._pacer.wait if self._pacer is not None else None
        return self.bound.step_plan(self._flag, self._base_inputs, self.callbacks, self, pace, self.statistics)

    def begin(self, run_steps: Optional[Callable[[int, int], int]] = None, bar=None) -> None:
        """Prepare stepping from ``k`` (after :meth:`initialize`) and record the row there; ``run_steps``:
        a loop over :meth:`plan` to use instead of the algorithm's (benchmarks)."""
        if run_steps is None:
            run_steps = self.master_algorithm.loop(self.plan())
        record = self.bound.recorder(self._rows)
        self._loop = (run_steps, record, self.writer, bar, max(1, self.K // 200) if bar is not None else self.K)
        self._emitted = len(self._rows)
        record(self.start_ns + self.k * self.h_ns)

    def advance(self, k_end: int) -> int:
        """Step from ``k`` to ``k_end`` (or until stopped), recording at the record points (after :meth:`begin`)."""
        run_steps, record, writer, bar, chunk = self._loop
        K, n_rec, k = self.K, self.n_rec, self.k
        while k < k_end:
            next_rec = (k // n_rec + 1) * n_rec
            k1 = min(next_rec, k_end, k + chunk)
            k = run_steps(k, k1)
            self.k = k
            if k == next_rec or k == K or self._flag[0]:
                record(self.start_ns + k * self.h_ns)
                new = self._rows[self._emitted:]
                self._emitted = len(self._rows)
                if writer is not None:
                    writer.add(new)
                for ob in self.observers:
                    if hasattr(ob, "on_rows"):
                        ob.on_rows(self, new)
            if bar is not None:
                bar.n = k
                bar.refresh() if (k == K) else bar.update(0)
            if self._flag[0]:
                break
        return k

    # ---------------------------------------------------------------- reuse
    def reset(self, parameters: Optional[Dict[str, Any]] = None, *, stop: Optional[float] = None,
              output=None) -> None:
        """Run again with the same unit instances (``keep_units=True``): reset every unit, apply changes.

        ``parameters``: ``{"unit.variable": value}`` (parameters or input start values), kept for later
        resets too.  ``stop``: a new stop time.  ``output``: a new CSV (None: no CSV).  Resetting an
        instance (fmi2Reset) is ~10x cheaper than creating it again (measured 0.3-4 ms vs 4-14 ms for
        the project's FMUs).
        """
        if not self.keep_units:
            raise RuntimeError("Execution.reset needs Execution(..., keep_units=True)")
        if self._closed:
            raise RuntimeError("this Execution is closed (its units were freed); make a new one")
        b = self.bound
        changes = b.parameter_changes(parameters or {})
        if stop is not None:
            b.set_stop(stop)
            self._mirror()
        self._overrides.update(changes)
        for p in b.units.values():
            p.unit.reset()
        for (u, v), val in self._overrides.items():
            b.units[u].params[v] = val
            b.units[u].unit.set_value(v, val)
        self.output = None if output is None else Path(output)
        self._rows = []
        self.k = 0
        self._flag[0] = 0
        self._cleaned = False
        self._initialized = False
        self._reset_pending = True
        self.result = None
        self.outcome, self.message = "reset", None

    # ------------------------------------------------------------------ run
    def run(self) -> np.ndarray:
        """Initialize if needed, step to the stop time, free every unit; return the results."""
        if self._closed:
            raise RuntimeError("this Execution is closed; make a new one")
        self._pacer = None
        self.writer = None
        self._t_start_wall = time.perf_counter()
        old_handlers = {}
        try:
            if self.handle_sigint and threading.current_thread() is threading.main_thread():
                for sig in _FLAG_OF:
                    old_handlers[sig] = signal.signal(sig, self._on_sigint)
            self._phase("open-output")
            if self.output is not None:
                sources = [d.source for d in self.system.units.values() if getattr(d, "source", None)]
                check_run_output(self.output, self.inputs + [Path(x) for x in sources])
                self.writer = CsvWriter(self.output, ["time"] + self.record)
                if self._sidecar is not None:  # a run after a reset: the previous run's file is done
                    self._sidecar.close()
                self._sidecar = Sidecar(sidecar_path(self.output))
                self._write_sidecar("running")
            self._phase("initialize")
            self.initialize()
            if self.real_time:
                self._pacer = self.pacer if self.pacer is not None else Pacer(rtf=self.rtf)
                self._pacer.should_stop = lambda: bool(self._flag[0])  # a signal ends a pacing sleep
            for ob in self.observers:
                if hasattr(ob, "on_start"):
                    ob.on_start(self)
            self.begin(bar=progress_bar(self.K, self.system.name) if self.progress else None)
            self._phase("loop")
            self._in_loop = True
            gc_was = gc.isenabled()
            t0_ns = self.start_ns + self.k * self.h_ns
            if self._pacer is not None:
                self._pacer.start(t0_ns)
            else:
                gc.disable()
            c0, w0 = time.process_time(), time.perf_counter()
            try:
                k = self.advance(self.K)
                if self._pacer is not None and not self._flag[0]:
                    self._pacer.wait(self.start_ns + k * self.h_ns)
            finally:
                self._in_loop = False  # the loop's times: recording included, setup/teardown not
                self.loop_wall, self.loop_cpu = time.perf_counter() - w0, time.process_time() - c0
                if self._pacer is not None:
                    self._pacer.stop()
                    self.realtime_summary = self._pacer.summary()
                elif gc_was:
                    gc.enable()
                bar = self._loop[3] if self._loop is not None else None
                if bar is not None:
                    bar.close()
            self.outcome, self.message = outcome_of(self._flag[0], self.time())
            self._phase("finish")
            self._finish(self.writer)
        except BaseException as e:
            self._fail_cleanup(e, self.writer)
            raise
        finally:
            for sig, old in old_handlers.items():
                signal.signal(sig, old)
        if self.outcome == "interrupted":
            raise Interrupted(self.message, self.result)
        if self.outcome == "terminated":
            raise Terminated(self.message, self.result, getattr(signal, _SIGNALS[self._flag[0]][0]))
        return self.result

    def _phase(self, name: str) -> None:
        """Enter a named phase of :meth:`run` (tests drive start-up interrupts from ``phase_hook``)."""
        self.phase = name
        if self.phase_hook is not None:
            self.phase_hook(name)

    def _on_sigint(self, signum, frame):
        """SIGINT/SIGTERM/SIGHUP: stop at the end of the step (at once before the loop or the 2nd time);
        only noted while a failure is cleaned up (safe state, terminate, free not cut short)."""
        flag = _FLAG_OF.get(signum, 1)
        if self.phase == "cleanup":
            self._flag[0] = self._flag[0] or flag
            return
        if self._flag[0] or not self._in_loop:
            self._flag[0] = self._flag[0] or flag
            sig, outcome = _SIGNALS[flag]
            msg = f"{outcome} by {sig} during {self.phase}"
            raise Interrupted(msg) if flag == 1 else Terminated(msg, signum=signum)
        self._flag[0] = flag

    # ------------------------------------------------------------- the end
    def _wall(self) -> float:
        now = time.perf_counter()
        return now - (self._t_start_wall if self._t_start_wall is not None else now)

    def _finish(self, writer):
        """Normal end (completed / interrupted / terminated / stopped): safe state, terminate, free, write."""
        errors = self._cleanup_calls(("safe_state", "terminate"))
        self._params_read = read_parameters(self.bound, self._initialized)
        if not self.keep_units:
            self._free_units()
        self.result = to_structured(["time"] + self.record, self._rows)
        self.wall_time = self._wall()
        if writer is not None:
            writer.close()
        if self.output is not None:
            self._write_sidecar(self.outcome, self.message)
        for ob in self.observers:
            if hasattr(ob, "on_end"):
                ob.on_end(self)
        if errors and self.outcome == "completed":
            e = errors[0]
            self.outcome, self.message = "failed", str(e)
            if self.output is not None:
                self._write_sidecar(self.outcome, self.message)
            raise e

    def _cleanup_calls(self, calls, skip=None) -> List[BaseException]:
        return cleanup_calls(self._made, calls, self.cleanup_errors, skip)

    def _fail_cleanup(self, exc: BaseException, writer=None):
        """Failure: every recorded row written, every unit freed (not fatal ones), sidecar says why."""
        if isinstance(exc, Terminated):
            self.outcome, self.message = "terminated", f"{exc} (t={self.time():.9g} s)"
        elif isinstance(exc, KeyboardInterrupt):
            self.outcome, self.message = "interrupted", f"interrupted at t={self.time():.9g} s"
        else:
            self.outcome = "failed"
            self.message = str(exc).strip() or type(exc).__name__
        failed = exc.unit if isinstance(exc, UnitError) else None
        if self._cleaned:
            return
        self._cleaned = True
        self.phase = "cleanup"  # a signal from here on is noted, not raised (see _on_sigint)
        if not self._closed:  # a write error at the very end comes after the units were freed: never call them
            self._cleanup_calls(("safe_state", "terminate"), skip=failed)
            try:
                self._params_read = read_parameters(self.bound, self._initialized, skip=failed)
            except Exception as e:  # noqa: BLE001
                self._params_read = None
                self.cleanup_errors.append(cleanup_error(None, "read parameters", e))
            self._free_units()
        self.result = to_structured(["time"] + self.record, self._rows)
        self.wall_time = self._wall()
        if writer is not None:
            flush_after_failure(writer, self._rows[self._emitted:], self.cleanup_errors)  # t=0 row included
            self._emitted = len(self._rows)
        if self.output is not None and self._sidecar is not None:
            try:
                self._write_sidecar(self.outcome, self.message)
            except Exception as e:  # noqa: BLE001 - the sidecar itself cannot be written
                self.cleanup_errors.append(cleanup_error(None, "write sidecar", e))
        try:
            exc.result = self.result  # type: ignore[attr-defined]
        except AttributeError:
            pass
        for ob in self.observers:
            try:
                if hasattr(ob, "on_end"):
                    ob.on_end(self)
            except Exception as e:  # noqa: BLE001
                self.cleanup_errors.append(cleanup_error(None, f"observer {type(ob).__name__}.on_end", e))

    def _free_units(self):
        self._cleanup_calls(("free",))
        self._closed = True

    def close(self):
        if not self._closed:
            self._cleanup_calls(("safe_state",))
            self._free_units()
        if self._sidecar is not None:
            self._sidecar.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ------------------------------------------------------------ provenance
    def provenance(self) -> Dict[str, Any]:
        """What the sidecar records about this run (see :func:`~vrtcosim.engine.provenance.run_provenance`)."""
        params = self._params_read or read_parameters(self.bound, self._initialized)
        return run_provenance(self, params)

    def _write_sidecar(self, outcome: str, message: Optional[str] = None):
        """The sidecar, rewritten in place (its space was reserved before the first step)."""
        d = dict(self.provenance(), outcome=outcome, message=message, cleanup_errors=list(self.cleanup_errors),
                 pid=os.getpid(), wall_time_s=self._wall(), csv=Path(self.output).name,
                 rows=self.writer.rows if self.writer is not None else len(self._rows))  # the rows on disk
        if self._sidecar is None:
            self._sidecar = Sidecar(sidecar_path(self.output))
        self._sidecar.write(d)


def simulate(system: System, stop: Optional[float] = None, step: Optional[float] = None, algorithm=None,
             record: Optional[Sequence[str]] = None, interval: Optional[float] = None, output=None, **kwargs
             ) -> Result:
    """Run ``system`` and return the results (a :class:`Result`: structured array, ``time`` first, then
    ``unit.variable``).

    ``algorithm``: a name, ``"name:key=value,..."`` or an :class:`Algorithm`.  Keyword arguments go
    to :class:`Execution` (``fmu_dir``, ``start``, ``order``, ``callbacks``, ``observers``,
    ``manipulators``, ``real_time``, ``rtf``, ``pacer``, ``isolate``, ``progress``, ``units``,
    ``timeout``).
    """
    ex = Execution(system, stop=stop, step=step, algorithm=algorithm, record=record, interval=interval,
                   output=output, **kwargs)
    try:
        return ex.run().view(Result)
    finally:
        ex.close()
