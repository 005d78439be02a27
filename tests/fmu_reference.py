"""Reference trajectories of the four units: scenarios, a runner, the stored data.

Each scenario drives one unit's physics through :class:`vrtcosim.units.python.PhysicsUnit` (the
same code and call sequence as the FMU) with deterministic inputs, and records every output at
``keep`` evenly spaced steps (the run itself takes every step).  The stored file
``tests/data/fmu_reference.npz`` was written by ``python tests/fmu_reference.py`` from the code
before the step-cost work; ``tests/test_fmu_reference.py`` checks today's code against it.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parent / "data" / "fmu_reference.npz"


def _rng(seed):
    return np.random.Generator(np.random.PCG64(seed))


def _thruster_csv(t):
    """examples/thruster_input.csv: 0 V, then 5 V at 0.1 s, -3 V, ... (held)."""
    import csv

    rows = list(csv.reader(open(Path(__file__).resolve().parent.parent / "examples" / "thruster_input.csv")))[1:]
    pts = [(float(a), float(b)) for a, b in rows]
    v = 0.0
    for tk, vk in pts:
        if t >= tk:
            v = vk
    return {"voltage": v}


def _random_hold(seed, lo, hi, hold_steps, n, names):
    """Piecewise-constant random inputs: a new value every ``hold_steps`` steps."""
    r = _rng(seed)
    m = n // hold_steps + 2
    vals = {k: r.uniform(lo, hi, m) for k in names}
    return lambda k: {nm: float(vals[nm][k // hold_steps]) for nm in names}


def scenarios():
    """name -> (unit, parameters, step h [s], steps n, inputs(k, t) -> dict, keep)."""
    sc = {}
    # ---- thruster: the example input file at 1 ms and an odd step; random voltages (sign changes,
    # saturation, stops) with the slug, the printed (eq. 5) and the dc waveform; long steps
    sc["thruster_csv_1ms"] = ("thruster", {}, 1e-3, 2000, lambda k, t: _thruster_csv(t), 250)
    sc["thruster_csv_7ms"] = ("thruster", {}, 7.3e-3, 274, lambda k, t: _thruster_csv(t), 274)
    rv = _random_hold(11, -8.0, 8.0, 137, 20000, ["voltage"])
    sc["thruster_random_slug"] = ("thruster", {}, 1e-3, 20000, lambda k, t: rv(k), 250)
    sc["thruster_random_paper"] = ("thruster", {"waveform": 1}, 1e-3, 5000, lambda k, t: rv(k), 125)
    sc["thruster_random_dc"] = ("thruster", {"pulsation": False}, 1e-3, 5000, lambda k, t: rv(k), 125)
    rl = _random_hold(12, -7.0, 7.0, 3, 600, ["voltage"])
    sc["thruster_random_long_steps"] = ("thruster", {"start_steady": True, "eta": 5.0}, 0.137, 600,
                                        lambda k, t: rl(k), 150)
    # ---- vehicle: random thrust and current, with and without the current's inertia force
    rveh = _random_hold(21, -1.5, 1.5, 50, 100000, ["thrust", "current_velocity", "current_acceleration"])
    sc["vehicle_random_1ms"] = ("vehicle", {}, 1e-3, 20000, lambda k, t: rveh(k), 250)
    sc["vehicle_random_inertia"] = ("vehicle", {"inertia_coefficient": 2.0, "v0": -0.3}, 1e-2, 20000,
                                    lambda k, t: rveh(k), 250)
    sc["vehicle_coast"] = ("vehicle", {"v0": 0.5}, 0.5, 2000,
                           lambda k, t: {"thrust": 0.0, "current_velocity": 0.05, "current_acceleration": 0.0}, 200)

    # ---- controller: a vehicle-like position and a pulsating thrust, both laws and observer forms
    def ctrl_in(k, t):
        x = 0.05 * math.sin(0.7 * t) + 0.01 * math.sin(5.0 * t + 1.0)
        T = 0.5 * (1.0 + math.sin(2.0 * math.pi * 20.0 * t)) ** 2 * math.cos(0.3 * t)
        return {"position_setpoint": 0.075 if t < 20.0 else -0.02, "position": x, "thrust": T}

    sc["controller_pd_1ms"] = ("controller", {}, 1e-3, 40000, ctrl_in, 250)
    sc["controller_observer_1ms"] = ("controller", {"law": 1}, 1e-3, 40000, ctrl_in, 250)
    sc["controller_observer_linear_10ms"] = ("controller", {"law": 1, "observer_form": 1, "linearization": 1,
                                                            "paper_time_constant": True}, 1e-2, 6000, ctrl_in, 200)
    sc["controller_reference_5ms"] = ("controller", {"use_reference": True, "ref_offset": 0.01}, 5e-3, 12000,
                                      ctrl_in, 200)
    # ---- ocean: the default sea, coarse and fine, and the single-sine mode
    sc["ocean_default_100ms"] = ("ocean", {}, 0.1, 10000, lambda k, t: {}, 250)
    sc["ocean_default_1ms"] = ("ocean", {}, 1e-3, 60000, lambda k, t: {}, 250)
    sc["ocean_other_sea"] = ("ocean", {"wind_speed": 8.0, "depth": 2.0, "seed": 7, "n_components": 317,
                                       "mean_current": 0.05}, 0.05, 4000, lambda k, t: {}, 200)
    sc["ocean_sine"] = ("ocean", {"mode": 2, "sine_amplitude": 0.1, "sine_omega": 0.8}, 0.01, 5000,
                        lambda k, t: {}, 100)
    return sc


def run(name, spec=None):
    """(t, outputs [keep, n_out], output names) of one scenario, through the PhysicsUnit."""
    from vrtcosim.units.api import NS
    from vrtcosim.units.python import PhysicsUnit

    unit, params, h, n, inputs, keep = spec or scenarios()[name]
    u = PhysicsUnit(unit)
    outs = [v.name for v in u.slave.SPEC if v.causality == "output"]
    ins = [v.name for v in u.slave.SPEC if v.causality == "input"]
    h_ns = int(round(h * NS))
    u.setup(params, 0, None)
    u.bind(ins, outs)
    first = inputs(0, 0.0)
    for k_, v in first.items():
        u.set_value(k_, v)
    u.exit_initialization()
    every = max(1, n // keep)
    ts, ys = [], []
    for k in range(n):
        t_ns = k * h_ns
        vals = inputs(k, (t_ns + h_ns) / NS)  # the samples at the end of the step (as Gauss-Seidel gives)
        if ins:
            u.set_inputs([vals.get(i, 0.0) for i in ins])
        u.step(t_ns, h_ns)
        if (k + 1) % every == 0:
            ts.append((t_ns + h_ns) / NS)
            ys.append([float(x) for x in u.get_outputs()])
    return np.array(ts), np.array(ys), outs


def write(path=DATA):
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {}
    for name in scenarios():
        t, y, outs = run(name)
        data[name + "/t"] = t
        data[name + "/y"] = y
        data[name + "/names"] = np.array(outs)
    np.savez_compressed(path, **data)
    return path


def deviations(path=DATA):
    """{scenario: {output: [max |y - y_ref|, max |y_ref|]}} of today's code against the stored file."""
    ref = np.load(path)
    out = {}
    for name in scenarios():
        _t, y, outs = run(name)
        y_ref = ref[name + "/y"]
        err = np.max(np.abs(y - y_ref), axis=0)
        scale = np.max(np.abs(y_ref), axis=0)
        out[name] = {n: [float(e), float(s)] for n, e, s in zip(outs, err, scale)}
    return out


TOLERANCE = DATA.with_name("fmu_reference_tolerance.json")
FLOOR, CEILING, MARGIN = 1e-12, 1e-9, 10.0


def measure_tolerances(path=TOLERANCE):
    """Run every scenario under each floating-point variant this CPU runs, write the bounds to ``path``.

    Per scenario and output: ``deviation``, the largest |y - y_ref| / max|y_ref| against the stored file
    over the variants; ``spread``, the largest difference between two variants (the part a CPU makes);
    ``tolerance`` = clamp(MARGIN x deviation, FLOOR, CEILING), what tests/test_fmu_reference.py allows.
    """
    import json
    import os
    import subprocess
    import tempfile

    from cpu_variants import cpu_model, runnable, variants

    ref = np.load(DATA)
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for vname, env in [("default", {})] + runnable():
            out = Path(tmp) / f"{vname}.npz"
            subprocess.run([sys.executable, __file__, str(out)], env={**os.environ, **env}, check=True,
                           stdout=subprocess.DEVNULL)
            runs[vname] = dict(np.load(out))
    table = {}
    for name in scenarios():
        y_ref = ref[name + "/y"]
        scale = np.max(np.abs(y_ref), axis=0)
        scale = np.where(scale > 0, scale, 1.0)
        ys = [r[name + "/y"] for r in runs.values()]
        dev = np.max([np.max(np.abs(y - y_ref), axis=0) for y in ys], axis=0) / scale
        spread = np.max([np.max(np.abs(a - b), axis=0) for a in ys for b in ys], axis=0) / scale
        table[name] = {str(n): {"deviation": float(d), "spread": float(sp),
                                "tolerance": float(min(CEILING, max(FLOOR, MARGIN * d)))}
                       for n, d, sp in zip(ref[name + "/names"], dev, spread)}
    doc = {"cpu": cpu_model(), "numpy": np.__version__, "variants_run": list(runs),
           "variants_not_runnable": {n: why for n, _e, why in variants() if why},
           "margin": MARGIN, "floor": FLOOR, "ceiling": CEILING, "scenarios": table}
    path.write_text(json.dumps(doc, indent=1) + "\n")
    return doc


if __name__ == "__main__":
    if sys.argv[1:2] == ["--deviations"]:
        import json

        json.dump(deviations(), sys.stdout)
    elif sys.argv[1:2] == ["--tolerances"]:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        d = measure_tolerances()
        worst = {n: max(c.values(), key=lambda v: v["tolerance"]) for n, c in d["scenarios"].items()}
        for n, w in worst.items():
            print(f"{n:34s} deviation {w['deviation']:.2e}  spread {w['spread']:.2e}  tolerance {w['tolerance']:.1e}")
        print("variants:", ", ".join(d["variants_run"]), "| not runnable:", d["variants_not_runnable"])
    else:
        p = write(Path(sys.argv[1]) if len(sys.argv) > 1 else DATA)
        print(p, p.stat().st_size, "bytes")
