"""The ``fixed-point`` stepping loop: the direct-feedthrough loop made consistent at every t_k.

Explicit coupling with zero-order hold, as Jacobi: the inputs held over [t_k, t_k+1] are the
other units' outputs at t_k.  With direct feedthrough those depend on the inputs, so at each
communication point ``u <- u + relaxation (C(y(x_k, u)) - u)`` is iterated until
``|C(y) - u| <= atol + rtol |C(y)|`` for every input (``C``: connections, sums, manipulators).
Every iteration after the first starts from the states saved at t_k (``get_state``/``set_state``;
fmi2Get/SetFMUstate for FMUs); units without inputs are never changed, so not saved.  t_0 is
solved by the initialization (:meth:`FixedPoint.solve_initial`); t_k+1 right after the step to
it, so the recorded row, the callbacks and the next step see a consistent loop.

Expected order 1 (inputs held over the step).  Without direct feedthrough on a connected path the
outputs are Jacobi's, bit for bit; a recorded *input* is the one held over the next step.  More
(and the measured order table): docs/master.md.
"""
from __future__ import annotations

from typing import List, Tuple

from vrtcosim.engine.loops import RunSteps, hooks, override_outputs, run_callbacks
from vrtcosim.engine.plan import NS, StepPlan
from vrtcosim.errors import VrtcosimError


class NotConverged(VrtcosimError, RuntimeError):
    """The fixed-point iteration did not make the loop consistent within ``max_iter`` iterations.

    ``t``: the communication point [s]; ``residual``: the largest |C(y) - u| over its tolerance;
    ``variables``: the inputs not converged, worst first, as ``(unit.variable, value, residual)``.
    """

    def __init__(self, t: float, iterations: int, variables: List[Tuple[str, float, float]], where: str = ""):
        self.t, self.iterations, self.variables = t, iterations, variables
        self.residual = abs(variables[0][2]) if variables else float("nan")
        worst = ", ".join(f"{n} (value {v:.9g}, residual {r:.3g})" for n, v, r in variables[:5])
        more = f" and {len(variables) - 5} more" if len(variables) > 5 else ""
        super().__init__(f"fixed-point: no convergence {where}at t={t:.9g} s within {iterations} iterations: "
                         f"residual {self.residual:.3g} at {worst}{more} (raise max_iter, lower relaxation or "
                         f"loosen atol/rtol)")


def residuals(targets, values, atol: float, rtol: float, names) -> List[Tuple[str, float, float]]:
    """``(name, target, target - value)`` of every entry outside ``atol + rtol*|target|``, worst first."""
    bad = []
    for n, g, v in zip(names, targets, values):
        d = g - v
        if not abs(d) <= atol + rtol * abs(g):  # NaN never converges
            bad.append((n, g, d))
    bad.sort(key=lambda x: -abs(x[2]) if x[2] == x[2] else float("-inf"))
    return bad


def fixed_point_loop(plan: StepPlan, atol: float, rtol: float, max_iter: int, relaxation: float) -> RunSteps:
    """``run_steps(k0, k1)`` of the fixed-point scheme (single rate; manipulators and callbacks apply)."""
    S0, H, K, FLAG, cbs, ex, pace = hooks(plan)
    units = []
    for s in plan.steps:
        a = s.capi
        c = (None,) * 7 if a is None else (a.component, a.set_real, a.do_step, a.get_real, a.in_vr, a.out_vr,
                                           a.error)
        units.append((s.copies, s.sums, s.man_in, s.man_out, s.ibuf, s.obuf, s.ni, s.no, *c, s.unit,
                      [0.0] * s.ni, [f"{s.name}.{v}" for v in s.inputs] or [f"{s.name}[{j}]" for j in range(s.ni)]))
    stats = plan.stats
    stats.update(steps=0, iterations=0, max_iterations=0)
    hs = H / NS

    def targets(copies, sums, man_in, I, G, t):
        """G = what the connections make of the current outputs (unconnected inputs keep their value)."""
        G[:] = I
        for j, src, si in copies:
            G[j] = src[si]
        for j, terms in sums:
            G[j] = sum([b[i] for b, i in terms])
        for j, src, si, fns in man_in:
            v = G[j] if src is I else (src[si] if src is not None else si)
            for fn in fns:
                v = fn(t, v)
            G[j] = v

    def read_outputs(t_ns: int) -> None:
        """Every unit's outputs at ``t_ns`` into its buffer, manipulators applied."""
        for copies, sums, man_in, man_out, I, O, ni, no, C, SR, DS, GR, VI, VO, E, U, G, names in units:
            if no:
                if GR is None:
                    O[:] = U.get_outputs()
                elif (s := GR(C, VO, no, O)) > 1:
                    raise E("fmi2GetReal", s, t_ns)
                if man_out:
                    override_outputs(man_out, O, t_ns / NS)

    def consistent(t_ns: int) -> int:
        """Iterate the loop at ``t_ns`` (outputs just read there) until consistent; the iterations done."""
        t = t_ns / NS
        saved = [(u[15], u[15].get_state()) for u in units if u[6]]  # a unit without inputs is not changed
        try:
            for copies, sums, man_in, man_out, I, O, ni, no, *_c, U, G, names in units:
                if ni:
                    targets(copies, sums, man_in, I, G, t)
                    I[:] = G
            for it in range(1, max_iter + 1):
                if it > 1:
                    for U, st in saved:
                        U.set_state(st)
                for copies, sums, man_in, man_out, I, O, ni, no, C, SR, DS, GR, VI, VO, E, U, G, names in units:
                    if ni:
                        if SR is None:
                            U.set_inputs(I)
                        elif (s := SR(C, VI, ni, I)) > 1:
                            raise E("fmi2SetReal", s, t_ns)
                read_outputs(t_ns)
                bad = []
                for copies, sums, man_in, man_out, I, O, ni, no, *_c, U, G, names in units:
                    if ni:
                        targets(copies, sums, man_in, I, G, t)
                        bad.extend(residuals(G, I, atol, rtol, names))
                if not bad:
                    return it
                if it == max_iter:
                    bad.sort(key=lambda x: -abs(x[2]) if x[2] == x[2] else float("-inf"))
                    raise NotConverged(t, max_iter, bad)
                for copies, sums, man_in, man_out, I, O, ni, no, *_c, U, G, names in units:
                    for j in range(ni):
                        I[j] += relaxation * (G[j] - I[j])
        finally:
            for U, st in saved:
                U.free_state(st)
        return max_iter  # not reached

    def run_steps(k0: int, k1: int) -> int:
        for k in range(k0, k1):
            t_ns = S0 + k * H
            t = t_ns / NS
            # the inputs are consistent at t_k (initialization, or the end of the previous step): step
            for copies, sums, man_in, man_out, I, O, ni, no, C, SR, DS, GR, VI, VO, E, U, G, names in units:
                if DS is None:
                    U.step(t_ns, H)
                elif (s := DS(C, t, hs, 0)) > 1:
                    raise E("fmi2DoStep", s, t_ns)
            read_outputs(t_ns + H)
            it = consistent(t_ns + H)
            stats["steps"] += 1
            stats["iterations"] += it
            if it > stats["max_iterations"]:
                stats["max_iterations"] = it
            if cbs:
                run_callbacks(cbs, ex, t_ns + H, FLAG)
            if FLAG[0]:
                return k + 1
        return k1

    return run_steps


def solve_initial(sweep, t0: float, atol: float, rtol: float, max_iter: int, relaxation: float) -> int:
    """Sweep the looped initial values until consistent (the same tolerance as every step)."""
    for it in range(1, max_iter + 1):
        changes = sweep(relaxation if it > 1 else 1.0)
        bad = [(n, v, d) for n, v, d in changes if not abs(d) <= atol + rtol * abs(v)]
        if not bad:
            return it
    bad.sort(key=lambda x: -abs(x[2]) if x[2] == x[2] else float("-inf"))
    raise NotConverged(t0, max_iter, bad, where="of the initial values ")
