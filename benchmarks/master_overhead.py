"""Master overhead: the four-FMU closed loop at a 1 ms step for 60 s of simulated time.

Several ways to run the same loop (the default system: ocean -> thruster -> vehicle -> controller,
Gauss-Seidel, the same parameters, the same initialization):

(a) master -- ``vrtcosim.engine.execution.Execution``: its stepping loop and its recording loop
              (vehicle.position every 10 ms), driven as ``Execution.run`` drives them (its public
              ``initialize`` / ``begin`` / ``advance``);
(b) fmpy   -- a plain loop of fmpy's FMU2Slave wrapper calls (setReal / doStep / getReal);
(a') general -- the same Execution with its general (multi-rate, hooks) loop forced (``begin(run_steps)``);
(c) floor  -- a hand-written loop of batched calls straight to the FMUs' C functions
              (fmi2SetReal / fmi2DoStep / fmi2GetReal on preallocated ctypes arrays) with the same FMI
              calls per step as the master (3 per unit, 2 for the ocean, which has no input), no status
              checks, no recording.

The machine this runs on is shared (other processes come and go), so the three run *interleaved in
chunks* of ``--chunk`` steps, each with its own FMU instances in this process, the order rotating from
chunk to chunk (and the order of creating their instances rotating from repeat to repeat): a burst
of load hits all three alike.  Per-chunk wall and process-CPU times are summed
per variant; the whole is repeated and medians are printed.  All three must end in the same state
(checked, bit for bit).  The same is then done with the FMUs replaced by C functions that return
fmi2OK at once, which isolates what each loop costs around the FMI calls.

Target: master within 1.1x of the floor's time.  Setup and teardown (once per run, not per step) are
outside the timing for all three.

    python benchmarks/master_overhead.py [--quick] [--repeats N] [--stop T] [--chunk N] [--fmu-dir DIR]
"""
from __future__ import annotations

import argparse
import ctypes
import gc
import os
import statistics
import sys
import time
from ctypes import c_double, c_uint
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


# ------------------------------------------------------------------------ the three loops
def _execution(system, stop, step, units=None):
    from vrtcosim.engine.execution import Execution

    ex = Execution(system, stop=stop, step=step, record=["vehicle.position"], interval=0.01, handle_sigint=False,
                   units=units)
    ex.initialize()
    return ex


class Master:
    """(a): the Execution's own loop advanced chunk by chunk, as ``Execution.run`` drives it.

    ``loop``: "fast" (the algorithm's choice for this plan: the single-rate loop without hooks) or
    "general" (Gauss-Seidel's multi-rate/hook loop forced on the same plan).
    """

    def __init__(self, system, stop, step, units=None, loop="fast"):
        from vrtcosim.engine import loops

        self.ex = ex = _execution(system, stop, step, units)
        if loop == "general":
            assert ex.algorithm == "gauss-seidel", ex.algorithm  # the default system's algorithm
            ex.begin(loops.gauss_seidel_general(ex.plan()))
        else:
            ex.begin()

    def advance(self, k_end):
        self.ex.advance(k_end)

    def final(self):
        return self.ex.rows[-1][1]

    def close(self):
        self.ex.close()


def _units(ex):
    return [(ex.bound.units[n].unit, ex.bound.units[n].inputs, ex.bound.units[n].outputs) for n in ex.order]


class Fmpy:
    """(b): fmpy's FMU2Slave wrappers, on instances set up and initialized by an Execution."""

    def __init__(self, system, stop, step):
        self.ex = ex = _execution(system, stop, step)
        units = _units(ex)
        pos = {u.name: i for i, (u, _, _) in enumerate(units)}
        self.plan = []
        for u, ins, outs in units:
            copies = [(ins.index(c.dst_var), pos[c.src_unit], units[pos[c.src_unit]][2].index(c.src_var))
                      for c in ex.connections if c.dst_unit == u.name]
            api = u.c_api()
            self.plan.append((u.slave, [u.value_reference(n) for n in ins], [u.value_reference(n) for n in outs],
                              copies, list(api.in_buf), list(api.out_buf)))
        self.vals = [p[5] for p in self.plan]
        self.h, self.h_ns, self.k = step, ex.h_ns, 0
        iv = [u.name for u, _, _ in units].index("vehicle")
        self.where = (iv, units[iv][2].index("position"))

    def advance(self, k_end):
        plan, vals, h, h_ns = self.plan, self.vals, self.h, self.h_ns
        for k in range(self.k, k_end):
            t = k * h_ns / 1e9  # the master's time: integer ns, converted once
            for fmu, vi, vo, cs, iv, ov in plan:
                for di, si, so in cs:
                    iv[di] = vals[si][so]
                if vi:
                    fmu.setReal(vi, iv)
                fmu.doStep(t, h, 0)
                if vo:
                    ov[:] = fmu.getReal(vo)
        self.k = k_end

    def final(self):
        return self.vals[self.where[0]][self.where[1]]

    def close(self):
        self.ex.close()


class Floor:
    """(c): hand-written for the default system's four units in its Gauss-Seidel order; raw C calls."""

    def __init__(self, system, stop, step, units=None):
        self.ex = ex = _execution(system, stop, step, units)
        assert ex.order == ["ocean", "thruster", "vehicle", "controller"], ex.order
        self.apis = [ex.bound.units[n].unit.c_api() for n in ex.order]
        self.names = {n: (ex.bound.units[n].inputs, ex.bound.units[n].outputs) for n in ex.order}
        self.h, self.h_ns, self.k = step, ex.h_ns, 0

    def advance(self, k_end):
        o, t_, v, c = self.apis
        ins = {n: i for n, (i, _) in self.names.items()}
        outs = {n: o_ for n, (_, o_) in self.names.items()}
        # index pairs resolved once per chunk (as the master resolves them once per run)
        t_v, s_t_v = ins["thruster"].index("voltage"), outs["controller"].index("voltage")
        v_th, s_v_th = ins["vehicle"].index("thrust"), outs["thruster"].index("thrust_step_average")
        v_cu, s_v_cu = ins["vehicle"].index("current_velocity"), outs["ocean"].index("current_velocity")
        c_th, s_c_th = ins["controller"].index("thrust"), outs["thruster"].index("thrust_step_average")
        c_po, s_c_po = ins["controller"].index("position"), outs["vehicle"].index("position")
        co, DSo, GRo, VOo, o_out = o.component, o.do_step, o.get_real, o.out_vr, o.out_buf
        ct, SRt, DSt, GRt, VIt, VOt, t_in, t_out = (t_.component, t_.set_real, t_.do_step, t_.get_real, t_.in_vr,
                                                    t_.out_vr, t_.in_buf, t_.out_buf)
        cv, SRv, DSv, GRv, VIv, VOv, v_in, v_out = (v.component, v.set_real, v.do_step, v.get_real, v.in_vr,
                                                    v.out_vr, v.in_buf, v.out_buf)
        cc, SRc, DSc, GRc, VIc, VOc, c_in, c_out = (c.component, c.set_real, c.do_step, c.get_real, c.in_vr,
                                                    c.out_vr, c.in_buf, c.out_buf)
        NOo, NIt, NOt, NIv, NOv, NIc, NOc = (len(o_out), len(t_in), len(t_out), len(v_in), len(v_out), len(c_in),
                                             len(c_out))
        h, h_ns = self.h, self.h_ns
        for k in range(self.k, k_end):
            t = k * h_ns / 1e9  # the master's time: integer ns, converted once
            DSo(co, t, h, 0)
            GRo(co, VOo, NOo, o_out)
            t_in[t_v] = c_out[s_t_v]
            SRt(ct, VIt, NIt, t_in)
            DSt(ct, t, h, 0)
            GRt(ct, VOt, NOt, t_out)
            v_in[v_th] = t_out[s_v_th]
            v_in[v_cu] = o_out[s_v_cu]
            SRv(cv, VIv, NIv, v_in)
            DSv(cv, t, h, 0)
            GRv(cv, VOv, NOv, v_out)
            c_in[c_th] = t_out[s_c_th]
            c_in[c_po] = v_out[s_c_po]
            SRc(cc, VIc, NIc, c_in)
            DSc(cc, t, h, 0)
            GRc(cc, VOc, NOc, c_out)
        self.k = k_end

    def final(self):
        return self.apis[2].out_buf[self.names["vehicle"][1].index("position")]

    def close(self):
        self.ex.close()


# ------------------------------------------------------------- FMUs that do nothing
def null_units(system):
    """Units with the FMUs' variables whose C functions return fmi2OK at once (libc ``abs(0) = 0``).

    The other arguments are passed and converted by ctypes with the argument types fmpy gives the real
    functions, then ignored (SysV ABI), so each loop pays its full cost around the FMI calls.
    """
    from vrtcosim.units.api import CApi, Unit
    from vrtcosim.units.fmu import FmuUnit

    def null(*argtypes):
        return ctypes.CFUNCTYPE(ctypes.c_int, *argtypes)(("abs", ctypes.CDLL(None)))

    arr = (ctypes.c_void_p, ctypes.POINTER(c_uint), ctypes.c_size_t, ctypes.POINTER(c_double))
    set_real, get_real = null(*arr), null(*arr)
    do_step = null(ctypes.c_void_p, c_double, c_double, ctypes.c_int)

    class Null(Unit):
        def __init__(self, name, variables):
            self.name, self._vars = name, variables

        def variables(self):
            return self._vars

        def setup(self, params, start_ns, stop_ns):
            pass

        def bind(self, inputs, outputs):
            self._in, self._out = (c_double * len(inputs))(), (c_double * len(outputs))()
            self._vi, self._vo = (c_uint * len(inputs))(), (c_uint * len(outputs))()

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

    return {n: Null(n, FmuUnit(n, d.source).variables()) for n, d in system.units.items()}


# ------------------------------------------------------------------------ timing
def interleaved(makers, n, chunk, rotate=0):
    """Advance every variant chunk by chunk, rotating the order; return {name: (wall, cpu)}, {name: final}.

    ``rotate`` also rotates the order in which the variants' instances are *created* (the instances
    created first run measurably slower, ~5 %, in A/A tests here), so repeats balance it out.
    """
    r = rotate % len(makers)
    runs = {name: mk() for name, mk in makers[r:] + makers[:r]}
    runs = {name: runs[name] for name, _ in makers}
    wall = {name: 0.0 for name in runs}
    cpu = {name: 0.0 for name in runs}
    names = list(runs)
    gc.collect()
    gc.disable()
    try:
        for j, k0 in enumerate(range(0, n, chunk)):
            k1 = min(n, k0 + chunk)
            for name in names[j % len(names):] + names[:j % len(names)]:
                w0, c0 = time.perf_counter(), time.process_time()
                runs[name].advance(k1)
                wall[name] += time.perf_counter() - w0
                cpu[name] += time.process_time() - c0
    finally:
        gc.enable()
    finals = {name: r.final() for name, r in runs.items()}
    for r in runs.values():
        r.close()
    return {name: (wall[name], cpu[name]) for name in runs}, finals


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="5 s simulated, 3 repeats")
    ap.add_argument("--stop", type=float, default=None, help="simulated time [s] (default 60)")
    ap.add_argument("--step", type=float, default=1e-3, help="step [s] (default 0.001)")
    ap.add_argument("--repeats", type=int, default=None,
                    help="repeats (default 6, --quick 3: a multiple of 3 balances the creation order)")
    ap.add_argument("--chunk", type=int, default=1000, help="steps per interleaved chunk (default 1000)")
    ap.add_argument("--fmu-dir", default=str(ROOT / "build" / "fmus"))
    args = ap.parse_args(argv)
    stop = args.stop if args.stop is not None else (5.0 if args.quick else 60.0)
    repeats = args.repeats if args.repeats is not None else (3 if args.quick else 6)
    from vrtcosim.design import default_system
    from vrtcosim.fmu_build.build import ensure_fmus

    ensure_fmus(Path(args.fmu_dir), log=lambda m: print(m, file=sys.stderr))
    system = default_system(args.fmu_dir, stop=stop, step=args.step)
    n = int(round(stop / args.step))
    la = " ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"four-FMU closed loop (default system), step {args.step:g} s, {stop:g} s simulated = {n} steps; "
          f"{repeats} repeats, all interleaved in chunks of {args.chunk} steps; python "
          f"{sys.version.split()[0]}, {os.cpu_count()} CPUs, load average {la}", flush=True)
    makers = [("master", lambda: Master(system, stop, args.step)),
              ("general", lambda: Master(system, stop, args.step, loop="general")),
              ("fmpy", lambda: Fmpy(system, stop, args.step)),
              ("floor", lambda: Floor(system, stop, args.step))]
    wall = {m: [] for m, _ in makers}
    cpu = {m: [] for m, _ in makers}
    final = None
    for r in range(repeats):
        times, finals = interleaved(makers, n, args.chunk, rotate=r)
        if len(set(finals.values())) != 1 or (final is not None and final != finals["master"]):
            raise SystemExit(f"the loops disagree on the final vehicle.position: {finals} (before: {final!r})")
        final = finals["master"]
        for name, (w, c) in times.items():
            wall[name].append(w)
            cpu[name].append(c)
        print(f"  repeat {r + 1}: " + "   ".join(f"{name} {w:.2f} s wall, {c:.2f} s cpu"
                                                for name, (w, c) in times.items()), flush=True)
    mw = {k: statistics.median(v) for k, v in wall.items()}
    mc = {k: statistics.median(v) for k, v in cpu.items()}
    print(f"\nmedians over {repeats} repeats (final vehicle.position identical in all: {final!r} m)")
    print(f"  {'':<6} {'wall [s]':>9} {'steps/s':>9} {'/floor':>7}   {'cpu [s]':>9} {'steps/s':>9} {'/floor':>7}")
    for name, _ in makers:
        print(f"  {name:<6} {mw[name]:9.3f} {n / mw[name]:9,.0f} {mw[name] / mw['floor']:7.3f}   "
              f"{mc[name]:9.3f} {n / mc[name]:9,.0f} {mc[name] / mc['floor']:7.3f}")

    # the loops alone
    nmk = [("master", lambda: Master(system, stop, args.step, units=null_units(system))),
           ("general", lambda: Master(system, stop, args.step, units=null_units(system), loop="general")),
           ("floor", lambda: Floor(system, stop, args.step, units=null_units(system)))]
    nul = {"master": [], "general": [], "floor": []}
    for r in range(repeats):
        times, _ = interleaved(nmk, n, args.chunk, rotate=r)
        for name, (w, c) in times.items():
            nul[name].append(c)
    nm, nf = statistics.median(nul["master"]), statistics.median(nul["floor"])
    print(f"\nthe loops alone (FMUs replaced by C functions returning fmi2OK at once; cpu medians): master "
          f"{nm / n * 1e6:.2f} us/step, floor {nf / n * 1e6:.2f} us/step, i.e. the master adds "
          f"{(nm - nf) / n * 1e6:+.2f} us/step = {(nm - nf) / mc['floor'] * 100:+.2f} % of the floor's time with "
          f"the FMUs (their own work: ~{(mc['floor'] - nf) / n * 1e6:.0f} us/step)")
    ng = statistics.median(nul["general"])
    print(f"  loops alone: general {ng / n * 1e6:.2f} us/step")
    ratio_w, ratio_c = mw["master"] / mw["floor"], mc["master"] / mc["floor"]
    print(f"\nmaster / floor = {ratio_w:.3f} (wall), {ratio_c:.3f} (cpu); target <= 1.1.  Plain fmpy loop / master "
          f"= {mw['fmpy'] / mw['master']:.2f} (wall).  Load average now "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0 if min(ratio_w, ratio_c) <= 1.1 else 1


if __name__ == "__main__":
    sys.exit(main())
