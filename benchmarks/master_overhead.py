"""Master overhead: the four-FMU closed loop at a 1 ms step for 60 s of simulated time.

Three ways to run the same loop (the default system: ocean -> thruster ->
vehicle -> controller, Gauss-Seidel, the same parameters), timed in the same
process, interleaved, several repeats, medians printed:

(a) master  -- ``vrtcosim.execution.Execution`` (recording vehicle.position every 10 ms), its stepping
               loop as timed by the Execution itself (setup and teardown, once per run, left out as for
               (b) and (c));
(b) fmpy    -- a plain loop of fmpy's FMU2Slave wrapper calls (setReal / doStep / getReal);
(c) floor   -- a hand-written loop of batched calls straight to the FMUs' C functions
               (fmi2SetReal / fmi2DoStep / fmi2GetReal on preallocated ctypes arrays), the same
               FMI calls per step as the master makes (3 per unit, 2 for the ocean, which has no input).

Target: master within 1.1x of the floor's time.  All three must end in the same state (checked).
Times are reported as wall time and as the process's CPU time; on a shared machine the CPU time is
the robust measure (wall time includes waiting for other processes), and the target is judged on it.

    python benchmarks/master_overhead.py [--quick] [--repeats N] [--stop T] [--fmu-dir DIR]
"""
from __future__ import annotations

import argparse
import gc
import os
import statistics
import sys
import time
from ctypes import c_double, c_uint
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _prepared(system, stop, step):
    """An Execution set up and initialized exactly as for (a); its units are then driven by hand.

    Returns (execution, [(unit, input names, output names)] in the Gauss-Seidel order, connections).
    """
    from vrtcosim.execution import Execution

    ex = Execution(system, stop=stop, step=step, record=["vehicle.position"], interval=0.01, handle_sigint=False)
    ex.initialize()
    units = [(ex._plans[n].unit, ex._plans[n].inputs, ex._plans[n].outputs) for n in ex.order]
    return ex, units, ex.connections


def _copies(units, connections):
    """For each unit: [(dst index, src unit index, src index)] of its connected inputs."""
    pos = {u.name: i for i, (u, _, _) in enumerate(units)}
    out = []
    for u, ins, _ in units:
        cs = []
        for c in connections:
            if c.dst_unit == u.name:
                si = pos[c.src_unit]
                cs.append((ins.index(c.dst_var), si, units[si][2].index(c.src_var)))
        out.append(cs)
    return out


def run_master(system, stop, step):
    from vrtcosim.execution import Execution

    ex = Execution(system, stop=stop, step=step, record=["vehicle.position"], interval=0.01,
                   handle_sigint=False)
    ex.initialize()
    res = ex.run()  # its stepping loop is timed inside (ex.loop_wall / ex.loop_cpu): code generation,
    ex.close()      # terminate/free and the results array are per run, not per step, and are left out
    return (ex.loop_wall, ex.loop_cpu), float(res["vehicle.position"][-1])


def run_fmpy(system, stop, step):
    ex, units, conns = _prepared(system, stop, step)
    cps = _copies(units, conns)
    plan = []
    for (u, ins, outs), cs in zip(units, cps):
        plan.append((u._fmu, [u._vr[n] for n in ins], [u._vr[n] for n in outs], cs, list(u._in_buf),
                     list(u._out_buf)))
    vals = [p[5] for p in plan]
    n = int(round(stop / step))
    h_ns = int(round(step * 1e9))
    gc.disable()
    c0, t0 = time.process_time(), time.perf_counter()
    for k in range(n):
        t = k * h_ns / 1e9  # the master's time: integer ns, converted once
        for fmu, vi, vo, cs, iv, ov in plan:
            for di, si, so in cs:
                iv[di] = vals[si][so]
            if vi:
                fmu.setReal(vi, iv)
            fmu.doStep(t, step, 0)
            if vo:
                ov[:] = fmu.getReal(vo)
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    gc.enable()
    iv = [u.name for u, _, _ in units].index("vehicle")
    x = vals[iv][units[iv][2].index("position")]
    ex.close()
    return (dt, dc), x


def run_floor(system, stop, step):
    ex, units, conns = _prepared(system, stop, step)
    n = int(round(stop / step))
    h_ns = int(round(step * 1e9))
    # hand-written for the default system's four units, in its Gauss-Seidel order, no status checks
    names = [u.name for u, _, _ in units]
    assert names == ["ocean", "thruster", "vehicle", "controller"], names
    (uo, _, _), (ut, _, _), (uv, _, _), (uc, _, _) = units
    o_out = uo._out_buf
    t_in, t_out = ut._in_buf, ut._out_buf
    v_in, v_out = uv._in_buf, uv._out_buf
    c_in, c_out = uc._in_buf, uc._out_buf
    (co, cpo), (ct, cpt), (cv, cpv), (cc, cpc) = [(u.c_api().component, u.c_api()) for u, _, _ in units]
    DSo, GRo, VOo, NOo = cpo.do_step, cpo.get_real, cpo.out_vr, len(o_out)
    SRt, DSt, GRt, VIt, VOt, NIt, NOt = cpt.set_real, cpt.do_step, cpt.get_real, cpt.in_vr, cpt.out_vr, len(t_in), len(t_out)
    SRv, DSv, GRv, VIv, VOv, NIv, NOv = cpv.set_real, cpv.do_step, cpv.get_real, cpv.in_vr, cpv.out_vr, len(v_in), len(v_out)
    SRc, DSc, GRc, VIc, VOc, NIc, NOc = cpc.set_real, cpc.do_step, cpc.get_real, cpc.in_vr, cpc.out_vr, len(c_in), len(c_out)
    ci = {c.dst_unit + "." + c.dst_var: c for c in conns}
    # index pairs resolved once (the master resolves them the same way)
    def idx(dst_unit, dst_var):
        c = ci[f"{dst_unit}.{dst_var}"]
        src = dict((u.name, (u, outs)) for u, _, outs in units)[c.src_unit]
        return src[1].index(c.src_var)
    ins = {u.name: i for u, i, _ in units}
    t_v = ins["thruster"].index("voltage"); s_t_v = idx("thruster", "voltage")
    v_th = ins["vehicle"].index("thrust"); s_v_th = idx("vehicle", "thrust")
    v_cu = ins["vehicle"].index("current_velocity"); s_v_cu = idx("vehicle", "current_velocity")
    c_th = ins["controller"].index("thrust"); s_c_th = idx("controller", "thrust")
    c_po = ins["controller"].index("position"); s_c_po = idx("controller", "position")
    gc.disable()
    c0, t0 = time.process_time(), time.perf_counter()
    for k in range(n):
        t = k * h_ns / 1e9  # the master's time: integer ns, converted once
        DSo(co, t, step, 0)
        GRo(co, VOo, NOo, o_out)
        t_in[t_v] = c_out[s_t_v]
        SRt(ct, VIt, NIt, t_in)
        DSt(ct, t, step, 0)
        GRt(ct, VOt, NOt, t_out)
        v_in[v_th] = t_out[s_v_th]
        v_in[v_cu] = o_out[s_v_cu]
        SRv(cv, VIv, NIv, v_in)
        DSv(cv, t, step, 0)
        GRv(cv, VOv, NOv, v_out)
        c_in[c_th] = t_out[s_c_th]
        c_in[c_po] = v_out[s_c_po]
        SRc(cc, VIc, NIc, c_in)
        DSc(cc, t, step, 0)
        GRc(cc, VOc, NOc, c_out)
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    gc.enable()
    x = v_out[units[2][2].index("position")]
    ex.close()
    return (dt, dc), x


# ------------------------------------------------------------- the loops' own cost
class NullFmu:
    """Stands in for an FMU whose C functions return fmi2OK at once (libc abs(0) = 0).

    Used to measure what the master and the floor cost *around* the FMI calls: everything but the
    FMUs' own work.  Same variables, same bindings, same number of C calls per step.
    """

    def __new__(cls, real):
        import ctypes

        from vrtcosim.unit_api import CApi, Unit

        from vrtcosim.fmu_unit import _lock  # noqa: F401  (same module state as the real units)

        # abs(component = 0, ...) -> 0 = fmi2OK; the other arguments are ignored (SysV ABI), converted by ctypes
        # with the same argument types fmpy gives the real functions
        def null(*argtypes):
            return ctypes.CFUNCTYPE(ctypes.c_int, *argtypes)(("abs", ctypes.CDLL(None)))

        set_real = null(ctypes.c_void_p, ctypes.POINTER(c_uint), ctypes.c_size_t, ctypes.POINTER(c_double))
        get_real = null(ctypes.c_void_p, ctypes.POINTER(c_uint), ctypes.c_size_t, ctypes.POINTER(c_double))
        do_step = null(ctypes.c_void_p, c_double, c_double, ctypes.c_int)

        class _Null(Unit):
            def __init__(self):
                self.name = real.name
                self._vars = real.variables()

            def variables(self):
                return self._vars

            def setup(self, params, start_ns, stop_ns):
                pass

            def bind(self, inputs, outputs):
                self._in = (c_double * len(inputs))()
                self._out = (c_double * len(outputs))()
                self._vi = (c_uint * len(inputs))()
                self._vo = (c_uint * len(outputs))()

            def set_inputs(self, values):
                pass

            def get_outputs(self):
                return self._out

            def exit_initialization(self):
                pass

            def step(self, t_ns, h_ns):
                pass

            def c_api(self):
                return CApi(component=0, set_real=set_real, do_step=do_step, get_real=get_real, in_vr=self._vi,
                            in_buf=self._in, out_vr=self._vo, out_buf=self._out, error=None)

        return _Null()


def null_units(system):
    from vrtcosim.fmu_unit import FmuUnit

    return {n: NullFmu(FmuUnit(n, d.source)) for n, d in system.units.items()}


def run_null_master(system, stop, step):
    from vrtcosim.execution import Execution

    ex = Execution(system, stop=stop, step=step, record=["vehicle.position"], interval=0.01,
                   handle_sigint=False, units=null_units(system))
    ex.run()
    ex.close()
    return ex.loop_wall, ex.loop_cpu


def run_null_floor(system, stop, step):
    from vrtcosim.execution import Execution

    ex = Execution(system, stop=stop, step=step, record=["vehicle.position"], interval=0.01,
                   handle_sigint=False, units=null_units(system))
    ex.initialize()
    (uo, _, oo), (ut, it, ot), (uv, iv, ov), (uc, ic, oc) = [
        (ex._plans[n].unit.c_api(), ex._plans[n].inputs, ex._plans[n].outputs) for n in ex.order]
    n = int(round(stop / step))
    h_ns = int(round(step * 1e9))
    co, DSo, GRo, VOo, o_out = uo.component, uo.do_step, uo.get_real, uo.out_vr, uo.out_buf
    ct, SRt, DSt, GRt, VIt, VOt, t_in, t_out = ut.component, ut.set_real, ut.do_step, ut.get_real, ut.in_vr, \
        ut.out_vr, ut.in_buf, ut.out_buf
    cv, SRv, DSv, GRv, VIv, VOv, v_in, v_out = uv.component, uv.set_real, uv.do_step, uv.get_real, uv.in_vr, \
        uv.out_vr, uv.in_buf, uv.out_buf
    cc, SRc, DSc, GRc, VIc, VOc, c_in, c_out = uc.component, uc.set_real, uc.do_step, uc.get_real, uc.in_vr, \
        uc.out_vr, uc.in_buf, uc.out_buf
    NOo, NIt, NOt, NIv, NOv, NIc, NOc = len(oo), len(it), len(ot), len(iv), len(ov), len(ic), len(oc)
    gc.disable()
    c0, t0 = time.process_time(), time.perf_counter()
    for k in range(n):
        t = k * h_ns / 1e9
        DSo(co, t, step, 0)
        GRo(co, VOo, NOo, o_out)
        t_in[0] = c_out[0]
        SRt(ct, VIt, NIt, t_in)
        DSt(ct, t, step, 0)
        GRt(ct, VOt, NOt, t_out)
        v_in[0] = t_out[0]
        v_in[1] = o_out[0]
        SRv(cv, VIv, NIv, v_in)
        DSv(cv, t, step, 0)
        GRv(cv, VOv, NOv, v_out)
        c_in[0] = t_out[0]
        c_in[1] = v_out[0]
        SRc(cc, VIc, NIc, c_in)
        DSc(cc, t, step, 0)
        GRc(cc, VOc, NOc, c_out)
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    gc.enable()
    ex.close()
    return dt, dc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="5 s simulated, 3 repeats")
    ap.add_argument("--stop", type=float, default=None, help="simulated time [s] (default 60)")
    ap.add_argument("--step", type=float, default=1e-3, help="step [s] (default 0.001)")
    ap.add_argument("--repeats", type=int, default=None, help="repeats (default 5, --quick 3)")
    ap.add_argument("--fmu-dir", default=str(ROOT / "build" / "fmus"))
    args = ap.parse_args(argv)
    stop = args.stop if args.stop is not None else (5.0 if args.quick else 60.0)
    repeats = args.repeats if args.repeats is not None else (3 if args.quick else 5)
    from vrtcosim.cli_run import ensure_fmus
    from vrtcosim.design import default_system

    ensure_fmus(Path(args.fmu_dir))
    system = default_system(args.fmu_dir, stop=stop, step=args.step)
    n = int(round(stop / args.step))
    variants = [("master", run_master), ("fmpy", run_fmpy), ("floor", run_floor)]
    wall = {v: [] for v, _ in variants}
    cpu = {v: [] for v, _ in variants}
    finals = {}
    print(f"four-FMU closed loop (default system), step {args.step:g} s, {stop:g} s simulated = {n} steps, "
          f"{repeats} repeats, interleaved; python {sys.version.split()[0]}, {os.cpu_count()} CPUs, load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}", flush=True)
    for r in range(repeats):
        for name, fn in variants:
            (dt, dc), x = fn(system, stop, args.step)
            wall[name].append(dt)
            cpu[name].append(dc)
            finals.setdefault(name, x)
            if finals[name] != x:
                raise SystemExit(f"{name}: not deterministic ({finals[name]!r} vs {x!r})")
            print(f"  repeat {r + 1}: {name:<6} wall {dt:8.3f} s ({n / dt:8,.0f} steps/s)  "
                  f"cpu {dc:8.3f} s ({n / dc:8,.0f} steps/s)", flush=True)
    if len(set(finals.values())) != 1:
        raise SystemExit(f"the three loops disagree on the final position: {finals}")
    mw = {k: statistics.median(v) for k, v in wall.items()}
    mc = {k: statistics.median(v) for k, v in cpu.items()}
    print(f"\nmedians over {repeats} repeats (final vehicle.position identical in all three: {finals['master']!r} m)")
    print(f"  {'':<6} {'wall [s]':>9} {'steps/s':>9} {'/floor':>7}   {'cpu [s]':>9} {'steps/s':>9} {'/floor':>7}")
    for name, _ in variants:
        print(f"  {name:<6} {mw[name]:9.3f} {n / mw[name]:9,.0f} {mw[name] / mw['floor']:7.3f}   "
              f"{mc[name]:9.3f} {n / mc[name]:9,.0f} {mc[name] / mc['floor']:7.3f}")
    # what the loops cost around the FMI calls (FMUs replaced by C functions that return at once)
    nul = {"master": [], "floor": []}
    for r in range(repeats):
        nul["master"].append(run_null_master(system, stop, args.step)[1])
        nul["floor"].append(run_null_floor(system, stop, args.step)[1])
    nm, nf = statistics.median(nul["master"]), statistics.median(nul["floor"])
    per_fmu = (mc["floor"] - nf) / n
    print(f"\nthe loops alone (FMUs replaced by C functions returning fmi2OK at once, cpu medians): "
          f"master {nm / n * 1e6:.2f} us/step, floor {nf / n * 1e6:.2f} us/step; the FMUs' own work "
          f"~{per_fmu * 1e6:.0f} us/step; so the master adds {(nm - nf) / n * 1e6:.2f} us/step = "
          f"{(nm - nf) / mc['floor'] * 100:.2f} % of the floor's time")
    ratio = mc["master"] / mc["floor"]
    print(f"\nmaster / floor (process CPU time, robust to other load) = {ratio:.3f} (target <= 1.1); "
          f"wall-time ratio {mw['master'] / mw['floor']:.3f}; plain fmpy loop / master = "
          f"{mc['fmpy'] / mc['master']:.2f} (cpu); load average now {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0 if ratio <= 1.1 else 1


if __name__ == "__main__":
    sys.exit(main())
