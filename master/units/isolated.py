"""Per-unit process isolation: a unit running in a child process, behind the same interface.

More: docs/internals.md, section ``vrtcosim.units.isolated``.
"""
from __future__ import annotations

import ctypes
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
import traceback
import weakref
from typing import Any, Callable, Dict, Optional, Sequence

from vrtcosim.units.api import NS, Unit, UnitError, VarInfo

DEFAULT_TIMEOUT = 60.0
#: how often a child checks that its master is still there [s] (besides PR_SET_PDEATHSIG and the pipe's EOF)
PARENT_POLL_S = 0.25
#: the master's ends of every live child's pipe: a new child closes them, so a master's death is each
#: child's EOF (a child holding a sibling's master end would keep that sibling waiting for ever)
_parent_ends: "weakref.WeakSet" = weakref.WeakSet()


def _die_with_parent(ppid: int, pdeathsig: bool) -> None:  # pragma: no cover - runs in the child
    """End this child when its master dies: PR_SET_PDEATHSIG (Linux) and a thread watching the parent pid."""
    if pdeathsig and sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != ppid:  # the master died before the above took effect
        os._exit(1)

    def watch():
        while True:
            time.sleep(PARENT_POLL_S)
            if os.getppid() != ppid:
                os._exit(1)

    threading.Thread(target=watch, name="vrtcosim-parent-watch", daemon=True).start()


def _signal_name(code: Optional[int]) -> str:
    if code is None:
        return "still running"
    if code < 0:
        try:
            return f"killed by signal {-code} ({signal.Signals(-code).name})"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exited with status {code}"


def _child_main(conn, factory, name, ppid=None, close_fds=(), pdeathsig=False):  # pragma: no cover - in the child
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for fd in close_fds:  # the master's pipe ends inherited by fork (this child's own and its siblings')
        try:
            os.close(fd)
        except OSError:
            pass
    if ppid is not None:
        _die_with_parent(ppid, pdeathsig)
    unit = None
    code = 0
    try:
        try:
            unit = factory()
            conn.send(("ok", (unit.variables(), unit.provenance(), bool(getattr(unit, "real_time", False)),
                              bool(getattr(unit, "can_save_state", False)))))
        except BaseException as e:  # noqa: BLE001
            conn.send(("err", _pack_error(e, name)))
            return
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                break  # parent gone
            op = msg[0]
            try:
                if op == "step":
                    _, values, t_ns, h_ns = msg
                    if values is not None:
                        unit.set_inputs(values)
                    unit.step(t_ns, h_ns)
                    conn.send(("ok", tuple(unit.get_outputs())))
                elif op == "get":
                    if msg[1] is not None:
                        unit.set_inputs(msg[1])
                    conn.send(("ok", tuple(unit.get_outputs())))
                elif op == "free":
                    unit.free()
                    conn.send(("ok", None))
                    break
                elif op == "get_state":
                    st = unit.get_state()
                    if hasattr(st, "to_bytes"):  # an FMU state handle: serialize, then free the handle
                        data = st.to_bytes()
                        unit.free_state(st)
                        st = data
                    conn.send(("ok", st))
                else:  # generic method call
                    _, args = msg
                    res = getattr(unit, op)(*args)
                    if op in ("get_outputs",):
                        res = tuple(res)
                    conn.send(("ok", res))
            except BaseException as e:  # noqa: BLE001
                conn.send(("err", _pack_error(e, name)))
    finally:
        try:
            conn.close()
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)  # never run the parent's atexit handlers / destructors in a forked child


def _pack_error(e: BaseException, name: str):
    if isinstance(e, UnitError):
        return ("UnitError", (e.unit, e.call, e.t, e.detail, e.fatal))
    if isinstance(e, NotImplementedError):
        return ("NotImplementedError", str(e))
    if isinstance(e, (ValueError, KeyError, FileNotFoundError)):
        return (type(e).__name__, str(e))
    return ("Exception", f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=5)}")


def _unpack_error(err, name: str, call: str):
    kind, payload = err
    if kind == "UnitError":
        return UnitError(*payload[:4], fatal=payload[4])
    if kind == "NotImplementedError":
        return NotImplementedError(payload)
    if kind in ("ValueError", "KeyError", "FileNotFoundError"):
        return {"ValueError": ValueError, "KeyError": KeyError, "FileNotFoundError": FileNotFoundError}[kind](payload)
    return UnitError(name, call, None, f"raised in the child process: {payload.splitlines()[0]}")


class IsolatedUnit(Unit):
    """A unit built by ``factory()`` in a child process.

    ``factory`` must return a :class:`Unit`.  With the ``fork`` start method
    (the default on Linux) any callable works; with ``spawn`` it must be
    picklable (e.g. ``functools.partial(FmuUnit, name, path)``).
    """

    def __init__(self, name: str, factory: Callable[[], Unit], *, timeout: float = DEFAULT_TIMEOUT,
                 start_timeout: float = DEFAULT_TIMEOUT, start_method: Optional[str] = None):
        self.name = name
        self.timeout = float(timeout)
        if start_method is None:
            start_method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
        ctx = mp.get_context(start_method)
        self._conn, child = ctx.Pipe(duplex=True)
        forked = start_method == "fork"
        close_fds = [c.fileno() for c in list(_parent_ends) if not c.closed] + [self._conn.fileno()] if forked else []
        # PR_SET_PDEATHSIG fires when the forking *thread* ends: only from the main thread is that the master's end
        pdeathsig = threading.current_thread() is threading.main_thread()
        self._proc = ctx.Process(target=_child_main, args=(child, factory, name, os.getpid(), close_fds, pdeathsig),
                                 name=f"vrtcosim-unit-{name}", daemon=True)
        _parent_ends.add(self._conn)
        self._fatal = False
        self._freed = False
        self._t_ns: Optional[int] = None
        self._pending = None
        self._outputs: Sequence[float] = ()
        self._stale = True
        try:
            self._proc.start()
        except Exception as e:  # noqa: BLE001
            raise UnitError(name, "start child process", None, f"{type(e).__name__}: {e}", fatal=True) from None
        child.close()
        self._vars, self._prov, self.real_time, self._can_save = self._wait("start", start_timeout)
        self._prov = dict(self._prov, isolated=True, pid=self._proc.pid)

    # ------------------------------------------------------------- plumbing
    @property
    def fatal(self) -> bool:
        return self._fatal

    @property
    def pid(self) -> Optional[int]:
        return self._proc.pid

    def _dead(self, call: str, why: str) -> UnitError:
        self._fatal = True
        self._proc.join(timeout=1.0)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(timeout=5.0)
        t = None if self._t_ns is None else self._t_ns / NS
        return UnitError(self.name, call, t, f"{why}; child process {_signal_name(self._proc.exitcode)}", fatal=True)

    def _wait(self, call: str, timeout: float):
        try:
            ready = self._conn.poll(timeout)
        except (EOFError, OSError):
            ready = True
        if not ready:
            if self._proc.is_alive():
                self._fatal = True
                self._proc.kill()
                self._proc.join(timeout=5.0)
                t = None if self._t_ns is None else self._t_ns / NS
                raise UnitError(self.name, call, t, f"no answer from the child process within {timeout:g} s "
                                                    f"(killed it)", fatal=True)
            raise self._dead(call, "the child process stopped")
        try:
            status, value = self._conn.recv()
        except (EOFError, OSError, ConnectionError):
            raise self._dead(call, "the child process died") from None
        if status == "ok":
            return value
        err = _unpack_error(value, self.name, call)
        if isinstance(err, UnitError) and err.fatal:
            self._fatal = True
        raise err

    def _request(self, call: str, msg, timeout: Optional[float] = None):
        if self._fatal:
            t = None if self._t_ns is None else self._t_ns / NS
            raise UnitError(self.name, call, t, "the unit failed fatally earlier; no further call", fatal=True)
        try:
            self._conn.send(msg)
        except (BrokenPipeError, EOFError, OSError):
            raise self._dead(call, "the child process died") from None
        return self._wait(call, self.timeout if timeout is None else timeout)

    def _call(self, method: str, *args):
        return self._request(method, (method, args))

    # ------------------------------------------------------------ interface
    def variables(self) -> Dict[str, VarInfo]:
        return self._vars

    def provenance(self) -> Dict[str, Any]:
        return self._prov

    def setup(self, params, start_ns, stop_ns) -> None:
        self._t_ns = start_ns
        self._call("setup", params, start_ns, stop_ns)

    def bind(self, inputs, outputs) -> None:
        self._call("bind", list(inputs), list(outputs))
        self._pending = None
        self._stale = True

    def set_inputs(self, values) -> None:
        self._pending = tuple(values)

    def get_outputs(self):
        if self._pending is not None or self._stale:
            self._outputs = self._request("get_outputs", ("get", self._pending))
            self._pending = None
            self._stale = False
        return self._outputs

    def exit_initialization(self) -> None:
        if self._pending is not None:
            self._call("set_inputs", self._pending)
            self._pending = None
        self._call("exit_initialization")
        self._stale = True  # refetch: exit_initialization computes the outputs

    def step(self, t_ns: int, h_ns: int) -> None:
        self._t_ns = t_ns
        self._outputs = self._request("step", ("step", self._pending, t_ns, h_ns))
        self._pending = None
        self._stale = False

    # split step: the master starts every isolated unit's step, then collects the answers, so the
    # children compute in parallel (Jacobi: all units step from the same time point)
    def step_begin(self, t_ns: int, h_ns: int) -> None:
        self._t_ns = t_ns
        if self._fatal:
            raise UnitError(self.name, "step", t_ns / NS, "the unit failed fatally earlier; no further call",
                            fatal=True)
        try:
            self._conn.send(("step", self._pending, t_ns, h_ns))
        except (BrokenPipeError, EOFError, OSError):
            raise self._dead("step", "the child process died") from None
        self._pending = None

    def step_end(self) -> None:
        self._outputs = self._wait("step", self.timeout)
        self._stale = False

    def terminate(self) -> None:
        if not self._fatal and not self._freed:
            self._call("terminate")

    def safe_state(self) -> None:
        if not self._fatal and not self._freed:
            self._call("safe_state")

    def set_value(self, name, value) -> None:
        self._call("set_value", name, value)
        self._stale = True

    def get_value(self, name):
        return self._call("get_value", name)

    @property
    def can_save_state(self) -> bool:
        """What the unit in the child said when it started."""
        return self._can_save

    def get_state(self):
        return self._request("get_state", ("get_state",))

    def set_state(self, state) -> None:
        self._call("set_state", state)
        self._stale = True

    def reset(self) -> None:
        self._call("reset")
        self._pending = None
        self._stale = True

    def free(self) -> None:
        """Free the unit in the child and end the child (kill it if it does not answer)."""
        if self._freed:
            return
        self._freed = True
        try:
            if not self._fatal and self._proc.is_alive():
                try:
                    self._request("free", ("free",), timeout=min(self.timeout, 10.0))
                except UnitError:
                    pass
            self._proc.join(timeout=5.0)
        finally:
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join(timeout=5.0)
            try:
                self._conn.close()
            except OSError:
                pass

    def __del__(self):  # last resort: never leave a child behind
        try:
            if not self._freed and self._proc.is_alive():
                self._proc.kill()
        except (OSError, AttributeError, ValueError):  # already gone, or the interpreter is shutting down
            pass
