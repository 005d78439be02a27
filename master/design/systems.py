"""The default systems: the station-keeping vehicle with N thruster pairs, and its checks."""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

from vrtcosim.design.bindings import bindings_for, unit_parameters, verify_bindings
from vrtcosim.design.errors import DesignWarning
from vrtcosim.design.quantities import Design
from vrtcosim.system import Experiment, System
from vrtcosim.units.models import fmu_file, instance_name, model_of

# The default system's units, in declaration order: ocean -> thruster -> vehicle -> controller
# (the engine's Gauss-Seidel order).  A fact of this system, not the model list (the registry).
UNIT_ORDER = ("ocean", "thruster", "vehicle", "controller")
DEFAULT_STOP = 60.0
DEFAULT_STEP = 1e-3


def fmu_path(fmu_dir, model: str) -> Path:
    return Path(fmu_dir) / fmu_file(model)


def thruster_units(system: System) -> List[str]:
    """The units of ``system`` that are thrusters (``thruster``, ``thruster2``, ...), in declaration order."""
    return [n for n, d in system.units.items() if model_of(d) == "thruster"]


def default_system(fmu_dir="build/fmus", design: Optional[Design] = None, *, stop: float = DEFAULT_STOP,
                   step: float = DEFAULT_STEP, verify: bool = True, thruster_pairs: Optional[int] = None) -> System:
    """The docking-regime vehicle holding station in a Pierson-Moskowitz current under PD control.

    Units are declared ocean, thruster(s), vehicle, controller (the engine's
    Gauss-Seidel order); parameters come from ``design`` through the
    bindings, as system-level parameters (each quantity once) and as the
    resolved values of every unit.  ``thruster_pairs`` (default: the design's
    ``thruster_pairs``): units ``thruster``, ``thruster2``, ... all take the
    controller's voltage; ``vehicle.thrust`` and ``controller.thrust`` are the
    sum of their ``thrust_step_average``.  ``verify``: check every bound variable
    against the FMU's modelDescription when the FMU file exists.
    """
    design = design or Design()
    if thruster_pairs is not None:
        design = design.update({"thruster_pairs": thruster_pairs})
    design.validate()
    n = design.thruster_pairs
    sysm = System(name="vrtcosim_station_keeping",
                  description=("Docking-regime vehicle (Krieg & Mohseni 2010) holding station at the setpoint "
                               "in a Pierson-Moskowitz current under PD control"
                               + (f", {n} thruster pairs" if n > 1 else "")))
    per_model = unit_parameters(design)
    for model in UNIT_ORDER:
        count = n if model == "thruster" else 1
        for k in range(1, count + 1):
            sysm.add_unit(instance_name(model, k), fmu=str(fmu_path(fmu_dir, model)),
                          parameters=dict(per_model.get(model, {})), model=model)
    thrusters = thruster_units(sysm)
    sysm.connect("ocean.current_velocity", "vehicle.current_velocity")
    for th in thrusters:
        sysm.connect("controller.voltage", f"{th}.voltage")
    combine = "sum" if len(thrusters) > 1 else None
    for dst in ("vehicle.thrust", "controller.thrust"):
        for th in thrusters:
            sysm.connect(f"{th}.thrust_step_average", dst, combine=combine)
    sysm.connect("vehicle.position", "controller.position")
    if design.inertia_coefficient:
        # the current's inertia force needs the water's acceleration (off by default: eq. 9 as printed)
        sysm.connect("ocean.current_acceleration", "vehicle.current_acceleration")
    sysm.parameters = design.parameters()
    sysm.bindings = bindings_for(sysm)
    sysm.experiment = Experiment(start=0.0, stop=float(stop), step=float(step), algorithm="gauss-seidel")
    sysm.seeds = {"ocean.seed": int(design.seed)}
    if verify:
        verify_bindings(sysm)
    return sysm


def check_system(system: System, step: Optional[float] = None, stop: Optional[float] = None
                 ) -> List[DesignWarning]:
    """:meth:`Design.check` for a system's design and experiment (empty if it holds no design).

    ``step``/``stop`` override the system's experiment (e.g. ``run --step``).
    """
    if not any(n in system.parameters for n in Design.names()):
        return []
    design = Design.from_system(system)
    w = design.check(step=step if step is not None else system.experiment.step,
                     stop=stop if stop is not None else system.experiment.stop)
    if design.inertia_coefficient and "vehicle" in system.units and not any(
            c.dst == "vehicle.current_acceleration" for c in system.connections):
        w.append(DesignWarning("warning", "vehicle", "inertia_coefficient > 0 but vehicle.current_acceleration is "
                                                     "not connected: the current's inertia force stays 0"))
    w.extend(_check_pairs(system))
    return w


def _check_pairs(system: System) -> List[DesignWarning]:
    """Several thruster pairs: the controller's inversion assumes they are identical (say so; find those that aren't)."""
    pairs = thruster_units(system)
    if len(pairs) < 2:
        return []
    w = [DesignWarning("note", "thruster", f"{len(pairs)} thruster pairs ({', '.join(pairs)}): the observer law "
                                           f"inverts their summed steady map assuming identical pairs; the PD "
                                           f"law is unchanged, so its loop gain is {len(pairs)}x one pair's")]
    ref = system.units[pairs[0]].parameters
    for other in pairs[1:]:
        params = system.units[other].parameters
        diff = sorted(k for k in set(ref) | set(params) if ref.get(k) != params.get(k))
        if diff:
            w.append(DesignWarning("warning", "thruster",
                                   f"'{other}' differs from '{pairs[0]}' in {', '.join(diff)}: the controller's "
                                   f"inversion assumes identical pairs"))
    return w
