"""FMI glue shared by the four vrtcosim FMUs (written once, copied into each FMU).

A unit's slave subclasses :class:`VrtSlave` with ``SPEC`` (its :class:`Var` list) and
``make_model(params)`` (its physics object, :class:`ModelProtocol`); the model runs in
:class:`~.runner.ModelRunner`, the runner the master's physics units use too.  Bad parameters
or inputs are logged as fmi2Error and later steps return fmi2Discard (never fmi2Fatal, never a
NaN output); every entry point catches its own errors.  No scipy here.  Details: fmus/README.md.
"""
from __future__ import annotations

import math
import os
import sys
import traceback
from dataclasses import dataclass
from typing import Any, Dict, Optional, Tuple

from .runner import ModelRunner

try:  # pythonfmu is needed only inside an FMU or at build time
    from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
    from pythonfmu.default_experiment import DefaultExperiment
    from pythonfmu.enums import Fmi2Initial, Fmi2Status
    _HAVE_PYTHONFMU = True
except ImportError:  # pragma: no cover - physics can be used without it
    _HAVE_PYTHONFMU = False
    Fmi2Slave = object  # type: ignore


@dataclass(frozen=True)
class Var:
    """One FMU variable.

    ``depends`` (outputs only): names of the inputs this output depends on
    *directly* (feedthrough at one time instant).  ``()`` means the output is
    a function of the unit's state only and changes only in ``do_step``.
    """

    name: str
    type: str  # "Real" | "Integer" | "Boolean" | "String"
    causality: str  # "parameter" | "input" | "output" | "calculatedParameter" | "local"
    unit: str = ""
    description: str = ""
    start: Any = None
    depends: Tuple[str, ...] = ()
    variability: Optional[str] = None  # derived when None

    @property
    def resolved_variability(self) -> str:
        if self.variability:
            return self.variability
        if self.causality in ("parameter", "calculatedParameter"):
            return "fixed"
        return "continuous" if self.type == "Real" else "discrete"


def real_param(name, start, unit, description):
    return Var(name, "Real", "parameter", unit, description, float(start))


def int_param(name, start, description, unit=""):
    return Var(name, "Integer", "parameter", unit, description, int(start))


def bool_param(name, start, description):
    return Var(name, "Boolean", "parameter", "", description, bool(start))


def real_input(name, start, unit, description):
    return Var(name, "Real", "input", unit, description, float(start))


def real_output(name, unit, description, depends=()):
    return Var(name, "Real", "output", unit, description, 0.0, tuple(depends))


def calc_param(name, unit, description):
    return Var(name, "Real", "calculatedParameter", unit, description, 0.0)


class ModelProtocol:  # documentation only
    """What a unit's physics object provides (pure Python/numpy, no FMI).

    ``validate()``             raise ValueError("<parameter>: why") on bad parameters
    ``initialize(t0, inputs)`` set the state at the start time
    ``step(t, h, inputs)``     advance the state from t to t+h, inputs held over the step
    ``outputs(inputs)``        dict of output values at the current state and inputs
    ``derived()``              dict of calculated parameters (may be empty)
    ``get_state()``            JSON-serialisable dict of *all* hidden state
    ``set_state(state)``       restore it
    """


_PINNED = []


def pin_entry_module(resources) -> None:
    """Hold one more reference to the FMU entry module's globals (one per instance).

    Works around pythonfmu 0.7.0's loader, which drops one reference to that
    dict per instantiation (see vrtcosim.fmu_build.build.ENTRY_TEMPLATE).
    """
    try:

        if not resources:
            return
        path = str(resources)
        if path.startswith("file://"):
            path = path[7:]
        with open(os.path.join(path, "slavemodule.txt")) as f:
            name = f.readline().strip()
        mod = sys.modules.get(name)
        if mod is not None:
            _PINNED.append(mod.__dict__)
    except (OSError, ValueError, UnicodeError):  # no readable slavemodule.txt: nothing to pin, never fatal
        pass


def _where(exc: BaseException) -> str:
    """'file.py:123 in function' of the innermost frame of ``exc``'s traceback."""
    tb = traceback.extract_tb(exc.__traceback__)
    if not tb:
        return "no traceback"
    f = tb[-1]
    return f"{os.path.basename(f.filename)}:{f.lineno} in {f.name}"


def _finite(x) -> bool:
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


class VrtSlave(Fmi2Slave):
    """Base class for the vrtcosim slaves.  Subclasses set SPEC, make_model, metadata.

    Inputs and outputs live in a :class:`~.runner.ModelRunner` (the same runner the master's
    physics units use); get/set of them go straight to its buffers, everything else (parameters,
    calculated parameters) through pythonfmu's registered attributes.
    """

    SPEC: Tuple[Var, ...] = ()
    DESCRIPTION: str = ""
    DEFAULT_EXPERIMENT = (0.0, 10.0, 0.001)  # start, stop, step [s]

    # pythonfmu reads these as class attributes
    author = "vrtcosim developers"
    license = "MIT"
    version = "0.1.0"

    @staticmethod
    def make_model(params: Dict[str, Any]):  # pragma: no cover - abstract
        raise NotImplementedError

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        pin_entry_module(kwargs.get("resources"))
        self.description = self.DESCRIPTION
        start, stop, step = self.DEFAULT_EXPERIMENT
        self.default_experiment = DefaultExperiment(start_time=start, stop_time=stop, step_size=step)
        self._failure: Optional[str] = None
        self._time = 0.0
        self._inputs = [v for v in self.SPEC if v.causality == "input"]
        self._outputs = [v for v in self.SPEC if v.causality == "output"]
        self._params = [v for v in self.SPEC if v.causality == "parameter"]
        self._calc = [v for v in self.SPEC if v.causality == "calculatedParameter"]
        self._run = ModelRunner([(v.name, v.type, v.start) for v in self._inputs],
                                [(v.name, v.type) for v in self._outputs],
                                any(v.depends for v in self._outputs))
        self._real_in: Dict[int, str] = {}  # value reference -> name, Real inputs
        self._real_out: Dict[int, int] = {}  # value reference -> index in the runner's outputs
        for v in self.SPEC:
            self._register(v)

    # ----------------------------------------------------------- registration
    def _register(self, v: Var):
        cls = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}[v.type]
        causality = getattr(Fmi2Causality, v.causality)
        variability = getattr(Fmi2Variability, v.resolved_variability)
        kwargs = dict(causality=causality, variability=variability, description=v.description)
        if v.causality in ("output", "calculatedParameter"):
            kwargs["initial"] = Fmi2Initial.calculated
        run, name = self._run, v.name
        if v.causality == "input":
            kwargs["getter"] = lambda: run.inputs[name]
            kwargs["setter"] = lambda x: run.set_input(name, x)
        elif v.causality == "output":
            i = run.out_names.index(name)
            kwargs["getter"] = lambda: run.values[i]
            kwargs["setter"] = lambda x: run.values.__setitem__(i, x)
        else:
            setattr(self, name, v.start)
        var = cls(name, **kwargs)
        self.register_variable(var)
        if v.type == "Real" and v.causality == "input":
            self._real_in[var.value_reference] = name
        elif v.type == "Real" and v.causality == "output":
            self._real_out[var.value_reference] = run.out_names.index(name)

    # ------------------------------------------------------------------ helpers
    @property
    def _model(self):
        return self._run.model

    def _fail(self, msg: str):
        """Record a failure: logged as fmi2Error, later steps return Discard."""
        if self._failure is None:
            self._failure = msg
        self._say(msg, Fmi2Status.error)

    def _say(self, msg: str, status) -> None:
        """Log ``msg`` on one line, prefixed with the instance name, in the status's declared category
        (pythonfmu picks ``logStatus<Status>`` when declared, else the declared ``logAll``)."""
        line = " ".join(str(msg).split())
        self.log(f"{self.instance_name}: {line}", status)

    # -------------------------------------------------------------- lifecycle
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._time = float(start_time or 0.0)

    def exit_initialization_mode(self):
        run = self._run
        try:
            params = {v.name: getattr(self, v.name) for v in self._params}
            for v in self._params:
                if v.type == "Real" and not _finite(params[v.name]):
                    raise ValueError(f"parameter '{v.name}' is {params[v.name]!r} (must be a finite number)")
            model = self.make_model(params)
            model.validate()
            bad = run.find_bad()
            if bad:
                self._fail(f"bad input: {bad}")
                return
            run.attach(model)
            run.initialize(self._time)
            for name, val in model.derived().items():
                setattr(self, name, val)
            run.publish()
        except ValueError as e:
            run.model = None
            self._fail(f"bad parameter: {e}")
        except Exception as e:  # noqa: BLE001 - never let an exception reach pythonfmu
            run.model = None
            self._fail(f"initialization failed: {type(e).__name__}: {e} ({_where(e)})")

    def do_step(self, current_time, step_size):
        try:
            run = self._run
            if self._failure is not None:
                self._say(f"cannot step, {self._failure}", Fmi2Status.discard)
                return False
            if run.model is None:
                self._fail("do_step called before initialization")
                return False
            if not (step_size > 0.0 and step_size - step_size == 0.0):
                self._say(f"step size {step_size!r} must be > 0", Fmi2Status.discard)
                return False
            if run.bad is not None:
                self._fail(f"{run.bad} at t={current_time:.9g} s")
                return False
            run.step(current_time, step_size)
            self._time = current_time + step_size
            return True
        except Exception as e:  # noqa: BLE001
            self._fail(f"step at t={current_time:.9g} s failed: {type(e).__name__}: {e}")
            return False

    # ----------------------------------------- lazy direct-feedthrough outputs
    def set_real(self, vrs, values):
        try:
            names = self._real_in
            try:
                self._run.set_reals([names[vr] for vr in vrs], values)
            except KeyError:  # not only Real inputs: one by one, through pythonfmu
                for vr, x in zip(vrs, values):
                    n = names.get(vr)
                    if n is None:
                        super().set_real([vr], [x])
                    else:
                        self._run.set_reals((n,), (x,))
        except Exception as e:  # noqa: BLE001
            self._fail(f"set_real failed: {e}")

    def _refresh(self):
        if self._failure is None:
            self._run.refresh()

    def get_real(self, vrs):
        try:
            run = self._run
            if run.dirty and self._failure is None:
                run.refresh()
            vals, idx = run.values, self._real_out
            try:
                return [vals[idx[vr]] for vr in vrs]
            except KeyError:  # not only Real outputs
                return super().get_real(vrs)
        except Exception as e:  # noqa: BLE001
            self._fail(f"get_real failed: {e}")
            return [0.0 for _ in vrs]

    def get_integer(self, vrs):
        try:
            self._refresh()
            return super().get_integer(vrs)
        except Exception as e:  # noqa: BLE001
            self._fail(f"get_integer failed: {e}")
            return [0 for _ in vrs]

    def get_boolean(self, vrs):
        try:
            self._refresh()
            return super().get_boolean(vrs)
        except Exception as e:  # noqa: BLE001
            self._fail(f"get_boolean failed: {e}")
            return [False for _ in vrs]

    def set_integer(self, vrs, values):
        try:
            super().set_integer(vrs, values)
            self._run.dirty = True
        except Exception as e:  # noqa: BLE001
            self._fail(f"set_integer failed: {e}")

    def set_boolean(self, vrs, values):
        try:
            super().set_boolean(vrs, values)
            self._run.dirty = True
        except Exception as e:  # noqa: BLE001
            self._fail(f"set_boolean failed: {e}")

    # ------------------------------------------------------------ FMU state
    def _get_fmu_state(self) -> Dict[str, Any]:
        state = super()._get_fmu_state()
        model = self._run.model
        state["__vrt_hidden__"] = {
            "model": None if model is None else model.get_state(),
            "failure": self._failure,
            "time": self._time,
        }
        return state

    def _set_fmu_state(self, state: Dict[str, Any]):
        state = dict(state)
        hidden = state.pop("__vrt_hidden__", None)
        run = self._run
        super()._set_fmu_state(state)
        if hidden is not None:
            self._failure = hidden["failure"]
            self._time = hidden["time"]
            if hidden["model"] is not None:
                try:
                    if run.model is None:  # restored into an instance not yet initialized
                        params = {v.name: getattr(self, v.name) for v in self._params}
                        run.attach(self.make_model(params))
                    run.model.set_state(hidden["model"])
                except Exception as e:  # noqa: BLE001
                    self._fail(f"could not restore FMU state: {type(e).__name__}: {e}")
        run.dirty = False
