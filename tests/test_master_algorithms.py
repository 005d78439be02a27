"""Master algorithms: order, convergence to solve_ivp, determinism, Jacobi, multi-rate, isolation, hooks."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vrtcosim.engine.execution import Execution, Manipulator, dependency_order, simulate
from vrtcosim.engine.recording import read_csv, read_sidecar
from vrtcosim.system import System
from vrtcosim.units.python import PythonUnit, physics_system
from vrtcosim_fmus.common.glue import real_input, real_output

MS = 1e-3


# ------------------------------------------------------------------ probe units
class Clock:
    """Output y = the time at the end of the last step (t0 before the first)."""

    def __init__(self, p):
        pass

    def initialize(self, t0, inputs):
        self.t = t0

    def step(self, t, h, inputs):
        self.t = t + h

    def outputs(self, inputs):
        return {"y": self.t}


class Probe:
    """Logs every step (t, h, u); output z = the u of its last step (-1 before the first)."""

    def __init__(self, p):
        self.calls = []

    def initialize(self, t0, inputs):
        self.last = -1.0

    def step(self, t, h, inputs):
        self.calls.append((round(t, 12), round(h, 12), round(inputs["u"], 12)))
        self.last = inputs["u"]

    def outputs(self, inputs):
        return {"z": self.last}


def clock(name):
    return PythonUnit(name, [real_output("y", "s", "time")], Clock)


def probe(name):
    return PythonUnit(name, [real_input("u", 0.0, "s", "in"), real_output("z", "s", "last u")], Probe)


def _chain(slow_multiple=1):
    s = System("chain")
    s.add_unit("src", factory=clock)
    s.add_unit("slow", factory=probe, step_multiple=slow_multiple)
    s.add_unit("sink", factory=probe)
    s.connect("src.y", "slow.u")
    s.connect("slow.z", "sink.u")
    return s


# ------------------------------------------------------------------------ order
def test_dependency_order_cuts_cycles_at_the_first_declared_unit():
    edges = [("controller", "thruster"), ("thruster", "vehicle"), ("ocean", "vehicle"), ("vehicle", "controller"),
             ("thruster", "controller")]
    assert dependency_order(["ocean", "thruster", "vehicle", "controller"], edges) == \
        ["ocean", "thruster", "vehicle", "controller"]
    # the same cycle declared from the controller: cut there
    assert dependency_order(["controller", "ocean", "thruster", "vehicle"], edges) == \
        ["ocean", "controller", "thruster", "vehicle"]
    # a DAG: topological whatever the declaration order; a logger after the loop it watches
    assert dependency_order(["c", "b", "a"], [("a", "b"), ("b", "c")]) == ["a", "b", "c"]
    assert dependency_order(["log", "a", "b"], [("a", "b"), ("b", "a"), ("b", "log")]) == ["a", "b", "log"]


def test_default_system_runs_ocean_thruster_vehicle_controller(built_fmus, fmu_dir):
    from vrtcosim.design import default_system

    ex = Execution(default_system(fmu_dir, stop=0.01))
    try:
        assert ex.order == ["ocean", "thruster", "vehicle", "controller"]
    finally:
        ex.close()


def test_gauss_seidel_and_jacobi_sampling():
    """GS: a unit sees the outputs at t+h of the units before it; Jacobi: everything at t."""
    ex = Execution(_chain(), stop=5 * MS, step=MS, record=["sink.z"])
    ex.run()
    assert [c[2] for c in ex.units["slow"].model.calls] == [1e-3, 2e-3, 3e-3, 4e-3, 5e-3]
    assert [c[2] for c in ex.units["sink"].model.calls] == [1e-3, 2e-3, 3e-3, 4e-3, 5e-3]
    ex = Execution(_chain(), stop=5 * MS, step=MS, algorithm="jacobi")
    ex.run()
    assert [c[2] for c in ex.units["slow"].model.calls] == [0.0, 1e-3, 2e-3, 3e-3, 4e-3]
    assert [c[2] for c in ex.units["sink"].model.calls] == [-1.0, 0.0, 1e-3, 2e-3, 3e-3]


# -------------------------------------------------------------------- multi-rate
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_multi_rate(algorithm):
    """slow steps every 3 base steps (h = 3 ms), its last step shortened to end at the stop time."""
    ex = Execution(_chain(slow_multiple=3), stop=10 * MS, step=MS, algorithm=algorithm, interval=MS,
                   record=["slow.z", "sink.u"])
    res = ex.run()
    slow = ex.units["slow"].model.calls
    sink = ex.units["sink"].model.calls
    assert [(t, h) for t, h, _ in slow] == [(0.0, 3e-3), (3e-3, 3e-3), (6e-3, 3e-3), (9e-3, 1e-3)]
    assert [(t, h) for t, h, _ in sink] == [(round(k * 1e-3, 12), 1e-3) for k in range(10)]
    if algorithm == "gauss-seidel":
        assert [u for *_, u in slow] == [1e-3, 4e-3, 7e-3, 10e-3]  # sampled at its own points, after src
        # its outputs appear at the end of its step: 3, 6, 9 ms, and at the stop time
        assert [u for *_, u in sink] == [-1, -1, 1e-3, 1e-3, 1e-3, 4e-3, 4e-3, 4e-3, 7e-3, 10e-3]
    else:
        assert [u for *_, u in slow] == [0.0, 3e-3, 6e-3, 9e-3]
        assert [u for *_, u in sink] == [-1, -1, -1, 0.0, 0.0, 0.0, 3e-3, 3e-3, 3e-3, 6e-3]
    assert res["time"][-1] == 0.01 and len(res) == 11
    assert np.all(np.diff(res["time"]) > 0)


# ------------------------------------------------------------------- convergence
UC, XD, T_END = 0.03, 0.05, 3.0  # constant current [m/s], setpoint [m], duration [s]


def closed_loop_system(fmu_dir):
    from vrtcosim.design import apply_values, default_system

    s = default_system(fmu_dir, stop=T_END, step=0.01)
    apply_values(s, {"mode": 1, "mean_current": UC, "pulsation": False, "position_setpoint": XD})
    return s


def reference_solution(system):
    """The same equations integrated directly (DOP853, rtol 1e-11).

    Controller (law 0): T_f w' = e - w, e = x_d - x, V = clip(K (e + T_D (e - w)/T_f), +-V_max);
    thruster pair without pulsation: f = K_MC |V|, each unit's mean thrust
    T' = (C_v f^2 - T) max(f, sqrt(T/C_v))/tau* (rising at its command frequency, decaying at its own);
    vehicle: M v' = T+ - T- - C_d (v - u_c)|v - u_c|.
    """
    c = system.units["controller"].parameters
    th = system.units["thruster"].parameters
    ve = system.units["vehicle"].parameters
    K, TD, Tf, Vmax, KMC = c["K"], c["T_D"], c["derivative_filter"], th["V_max"], th["K_MC"]
    L = th["stroke_ratio"] * th["nozzle_diameter"]
    Cv = th["rho"] * math.pi ** 3 / 16 * L ** 2 * th["nozzle_diameter"] ** 2
    tau, M = th["tau_star"], ve["mass"]
    Cd = 0.5 * ve["rho"] * ve["aspect_ratio"] * ve["diameter"] ** 2 * ve["drag_coefficient"]

    def rhs(t, y):
        x, v, Tp, Tm, w = y
        e = XD - x
        V = min(Vmax, max(-Vmax, K * (e + TD * (e - w) / Tf)))
        f = KMC * min(abs(V), Vmax)
        fp, fm = (f, 0.0) if V > 0 else ((0.0, f) if V < 0 else (0.0, 0.0))
        dTp = (Cv * fp * fp - Tp) * max(fp, math.sqrt(max(Tp, 0.0) / Cv)) / tau
        dTm = (Cv * fm * fm - Tm) * max(fm, math.sqrt(max(Tm, 0.0) / Cv)) / tau
        vr = v - UC
        return [v, (Tp - Tm - Cd * vr * abs(vr)) / M, dTp, dTm, (e - w) / Tf]

    return solve_ivp(rhs, (0.0, T_END), [0.0, 0.0, 0.0, 0.0, XD], method="DOP853", rtol=1e-11, atol=1e-13,
                     dense_output=True, max_step=0.01)


def test_closed_loop_converges_to_solve_ivp_first_order(built_fmus, fmu_dir, capsys):
    """Constant current, PD holding a setpoint: co-simulation -> direct integration as h -> 0.

    Error = max |x(t) - x_ref(t)| on a 40 ms grid over 3 s.  The voltage is held over each step (the
    controller is a sampled one, zero-order hold), so both algorithms are first order; Jacobi adds one
    more step of delay on every connection, so its constant is larger.  Measured: observed order
    1.00 +- 0.05 for both, Gauss-Seidel's error ~4x smaller than Jacobi's.  The reference's own error
    (rtol 1e-11) is far below the smallest co-simulation error (~2e-5 m).
    """
    base = closed_loop_system(fmu_dir)
    phys = physics_system(base)
    ref = reference_solution(base)
    assert ref.success
    grid = np.arange(0.0, T_END + 1e-9, 0.04)
    xr = ref.sol(grid)[0]
    assert xr[-1] > 0.04  # it went to the setpoint against the current (not a trivial trajectory)
    steps = [0.02, 0.01, 0.005, 0.0025]
    errs = {}
    for alg in ("gauss-seidel", "jacobi"):
        errs[alg] = []
        for h in steps:
            r = simulate(phys, step=h, algorithm=alg, record=["vehicle.position"], interval=0.04)
            assert np.allclose(r["time"], grid, rtol=0, atol=1e-12)
            errs[alg].append(float(np.max(np.abs(r["vehicle.position"] - xr))))
        orders = [math.log2(a / b) for a, b in zip(errs[alg], errs[alg][1:])]
        with capsys.disabled():
            print(f"\n{alg}: h = {steps} s, max error = {['%.3g' % e for e in errs[alg]]} m, "
                  f"observed order = {['%.3f' % o for o in orders]}")
        assert all(abs(o - 1.0) < 0.1 for o in orders), (alg, orders)
    assert all(g < j for g, j in zip(errs["gauss-seidel"], errs["jacobi"]))
    # at least one point through the FMUs: bit-identical to the physics units
    a = simulate(base, step=0.01, record=["vehicle.position"], interval=0.04)
    b = simulate(phys, step=0.01, record=["vehicle.position"], interval=0.04)
    assert np.array_equal(a["vehicle.position"], b["vehicle.position"])
    assert float(np.max(np.abs(a["vehicle.position"] - xr))) == errs["gauss-seidel"][1]


# ------------------------------------------------------------------- determinism
def _default(fmu_dir, stop=1.0):
    from vrtcosim.design import default_system

    return default_system(fmu_dir, stop=stop)


def test_same_system_twice_is_bit_identical(built_fmus, fmu_dir, tmp_path):
    s = _default(fmu_dir)
    a = simulate(s, output=tmp_path / "a.csv")
    b = simulate(s, output=tmp_path / "b.csv")
    assert a.dtype == b.dtype and len(a) == 101
    for n in a.dtype.names:
        assert np.array_equal(a[n], b[n]), n
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    # the CSV holds the same doubles as the returned array (repr round trip)
    c = read_csv(tmp_path / "a.csv")
    for n in a.dtype.names:
        assert np.array_equal(a[n], c[n]), n
    side = read_sidecar(tmp_path / "a.csv")
    assert side["outcome"] == "completed" and side["rows"] == 101 and side["algorithm"] == "gauss-seidel"
    assert side["parameters"]["thruster"]["C_v"] == pytest.approx(2.4526e-3, rel=1e-4)
    assert side["units"]["vehicle"]["sha256"] and side["seeds"]["ocean.seed"] == 1
    assert side["column_units"]["vehicle.position"] == "m"


def test_jacobi_does_not_depend_on_the_order_units_were_added(built_fmus, fmu_dir):
    s = _default(fmu_dir)
    r = System("reordered")
    for n in ("controller", "vehicle", "ocean", "thruster"):
        d = s.units[n]
        r.add_unit(n, fmu=d.source, parameters=dict(d.parameters))
    for c in reversed(s.connections):
        r.connect(c.src, c.dst)
    r.parameters, r.bindings, r.experiment = s.parameters, list(reversed(s.bindings)), s.experiment
    a = simulate(s, algorithm="jacobi")
    b = simulate(r, algorithm="jacobi")
    for n in a.dtype.names:
        assert np.array_equal(a[n], b[n]), n
    # Gauss-Seidel does depend on the order: an explicit order with the vehicle before the thruster
    # (the vehicle then integrates the previous step's thrust) changes the trajectory
    g1 = simulate(s)
    ex = Execution(s, order=["ocean", "vehicle", "thruster", "controller"])
    assert ex.order == ["ocean", "vehicle", "thruster", "controller"]
    g2 = ex.run()
    assert not np.array_equal(g1["vehicle.position"], g2["vehicle.position"])


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])  # Jacobi: the children step in parallel
def test_isolated_and_in_process_runs_agree(built_fmus, fmu_dir, algorithm):
    s = _default(fmu_dir, stop=0.5)
    a = simulate(s, interval=0.005, algorithm=algorithm)
    b = simulate(s, interval=0.005, isolate=True, algorithm=algorithm)
    for n in a.dtype.names:
        assert np.array_equal(a[n], b[n]), n


# ------------------------------------------------------------------------- hooks
def test_manipulator_callback_and_reader():
    seen = []

    def cb(ex, t_ns):
        seen.append((t_ns, rd()))
        return t_ns >= 4_000_000  # stop after the step ending at 4 ms

    s = _chain()
    ex = Execution(s, stop=10 * MS, step=MS, interval=MS, callbacks=[cb],
                   manipulators=[Manipulator("src.y", lambda t, v: 100.0 * v)])
    ex.initialize()
    rd = ex.reader("slow.z")
    res = ex.run()
    assert ex.outcome == "stopped" and res["time"][-1] == 0.004
    assert [c[2] for c in ex.units["slow"].model.calls] == [0.1, 0.2, 0.3, 0.4]  # overridden before use
    assert res["src.y"][1] == pytest.approx(0.1)  # the recorder sees the override too
    assert seen[-1] == (4_000_000, pytest.approx(0.4))


def test_reuse_instances_with_reset(built_fmus, fmu_dir, tmp_path):
    """keep_units + reset(): the same instances run again (changed parameters, new stop) = fresh runs."""
    s = _default(fmu_dir, stop=0.3)
    ex = Execution(s, keep_units=True, record=["vehicle.position", "controller.voltage"])
    first = ex.run()
    units = dict(ex.units)
    ex.reset()
    again = ex.run()
    assert np.array_equal(first["vehicle.position"], again["vehicle.position"])
    ex.reset({"controller.K": 30.0}, stop=0.4, output=tmp_path / "r.csv")
    changed = ex.run()
    assert ex.units == units  # the same objects, not new instances
    ex.close()
    s2 = _default(fmu_dir, stop=0.4)
    s2.units["controller"].parameters["K"] = 30.0
    s2.bindings = [b for b in s2.bindings if (b.unit, b.variable) != ("controller", "K")]
    fresh = simulate(s2, record=["vehicle.position", "controller.voltage"])
    for n in fresh.dtype.names:
        assert np.array_equal(changed[n], fresh[n]), n
    assert not np.array_equal(changed["vehicle.position"][:31], first["vehicle.position"])
    assert read_sidecar(tmp_path / "r.csv")["parameters"]["controller"]["K"] == 30.0
    with pytest.raises(RuntimeError, match="closed"):
        ex.reset()
