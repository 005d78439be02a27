"""The stepping loops: ``run_steps(k0, k1) -> k`` over a prepared :class:`~vrtcosim.engine.plan.StepPlan`.

Per step and unit: the input copies, one batched set, one step, one get (FMU units: their C
functions on preallocated ctypes arrays, status checked), no dicts, no allocation.  The fast
loops take single-rate plans without hooks; the general loops add multi-rate schedules,
manipulators, callbacks and real-time pacing.  A loop returns early (``k + 1``) when
``plan.flag[0]`` is set (Ctrl-C, a callback), else ``k1``.
"""
from __future__ import annotations

from typing import Callable

from vrtcosim.engine.plan import NS, StepPlan

RunSteps = Callable[[int, int], int]


def gauss_seidel_fast(plan: StepPlan) -> RunSteps:
    """Units one after another, each sampling its inputs just before it steps."""
    units = [s.fast_tuple() for s in plan.steps]
    S0, H, FLAG = plan.start_ns, plan.h_ns, plan.flag

    def run_steps(k0: int, k1: int) -> int:
        for k in range(k0, k1):
            t_ns = S0 + k * H
            t = t_ns / NS
            for copies, sums, I, O, ni, no, C, SR, DS, GR, VI, VO, E, U, hs, hn in units:
                for j, src, si in copies:
                    I[j] = src[si]
                for j, terms in sums:
                    I[j] = sum([b[i] for b, i in terms])
                if DS is None:
                    if ni:
                        U.set_inputs(I)
                    U.step(t_ns, hn)
                    if no:
                        O[:] = U.get_outputs()
                    continue
                if ni:
                    s = SR(C, VI, ni, I)
                    if s > 1:
                        raise E("fmi2SetReal", s, t_ns)
                s = DS(C, t, hs, 0)
                if s > 1:
                    raise E("fmi2DoStep", s, t_ns)
                if no:
                    s = GR(C, VO, no, O)
                    if s > 1:
                        raise E("fmi2GetReal", s, t_ns + H)
            if FLAG[0]:
                return k + 1
        return k1

    return run_steps


def jacobi_fast(plan: StepPlan) -> RunSteps:
    """Every unit's inputs sampled at ``t``, then all step, then all outputs are read."""
    units = [s.fast_tuple() for s in plan.steps]
    begun = [s.unit for s in plan.steps if s.split]  # isolated units compute while the others step here
    inproc = [u for u, s in zip(units, plan.steps) if not s.split]
    S0, H, FLAG = plan.start_ns, plan.h_ns, plan.flag

    def run_steps(k0: int, k1: int) -> int:
        for k in range(k0, k1):
            t_ns = S0 + k * H
            t = t_ns / NS
            for copies, sums, I, O, ni, no, C, SR, DS, GR, VI, VO, E, U, hs, hn in units:
                for j, src, si in copies:
                    I[j] = src[si]
                for j, terms in sums:
                    I[j] = sum([b[i] for b, i in terms])
                if ni:
                    if SR is None:
                        U.set_inputs(I)
                    else:
                        s = SR(C, VI, ni, I)
                        if s > 1:
                            raise E("fmi2SetReal", s, t_ns)
            for U in begun:
                U.step_begin(t_ns, H)
            for copies, sums, I, O, ni, no, C, SR, DS, GR, VI, VO, E, U, hs, hn in inproc:
                if DS is None:
                    U.step(t_ns, hn)
                else:
                    s = DS(C, t, hs, 0)
                    if s > 1:
                        raise E("fmi2DoStep", s, t_ns)
            for U in begun:
                U.step_end()
            for copies, sums, I, O, ni, no, C, SR, DS, GR, VI, VO, E, U, hs, hn in units:
                if no:
                    if GR is None:
                        O[:] = U.get_outputs()
                    else:
                        s = GR(C, VO, no, O)
                        if s > 1:
                            raise E("fmi2GetReal", s, t_ns + H)
            if FLAG[0]:
                return k + 1
        return k1

    return run_steps


# ------------------------------------------------------------------ general loops
def _set(u, k: int, t: float, t_ns: int) -> None:
    """Feed one unit's inputs (copies, manipulators) and hand them to the unit."""
    I = u.ibuf
    for j, src, si in u.copies:
        I[j] = src[si]
    for j, terms in u.sums:
        I[j] = sum([b[i] for b, i in terms])
    for j, src, si, fns in u.man_in:
        v = src[si] if src is not None else si  # an unconnected input keeps its start value under the override
        for fn in fns:
            v = fn(t, v)
        I[j] = v
    if u.ni:
        a = u.capi
        if a is None:
            u.unit.set_inputs(I)
        else:
            s = a.set_real(a.component, a.in_vr, u.ni, I)
            if s > 1:
                raise a.error("fmi2SetReal", s, t_ns)


def _step(u, k: int, t: float, t_ns: int) -> None:
    h = u.rate.step_ns(k)
    a = u.capi
    if a is None:
        u.unit.step(t_ns, h)
    else:
        s = a.do_step(a.component, t, h / NS, 0)
        if s > 1:
            raise a.error("fmi2DoStep", s, t_ns)


def _get(u, t_end_ns: int) -> None:
    O = u.obuf
    if u.no:
        a = u.capi
        if a is None:
            O[:] = u.unit.get_outputs()
        else:
            s = a.get_real(a.component, a.out_vr, u.no, O)
            if s > 1:
                raise a.error("fmi2GetReal", s, t_end_ns)
    t_end = t_end_ns / NS
    for j, fns in u.man_out:
        v = O[j]
        for fn in fns:
            v = fn(t_end, v)
        O[j] = v


def _hooks(plan: StepPlan):
    S0, H, FLAG = plan.start_ns, plan.h_ns, plan.flag
    cbs, ex, pace = tuple(plan.callbacks), plan.execution, plan.pace
    return S0, H, FLAG, cbs, ex, pace


def gauss_seidel_general(plan: StepPlan) -> RunSteps:
    """Gauss-Seidel with multi-rate schedules, manipulators, callbacks and pacing."""
    steps = list(plan.steps)
    S0, H, FLAG, cbs, ex, pace = _hooks(plan)

    def run_steps(k0: int, k1: int) -> int:
        for k in range(k0, k1):
            t_ns = S0 + k * H
            t = t_ns / NS
            if pace is not None:
                pace(t_ns)
            for u in steps:
                r = u.rate
                if r.m == 1 or r.due(k):
                    _set(u, k, t, t_ns)
                    _step(u, k, t, t_ns)
                if r.m == 1 or r.ends(k):
                    _get(u, t_ns + H)
            for cb in cbs:
                if cb(ex, t_ns + H):
                    FLAG[0] = 2
            if FLAG[0]:
                return k + 1
        return k1

    return run_steps


def jacobi_general(plan: StepPlan) -> RunSteps:
    """Jacobi with multi-rate schedules, manipulators, callbacks and pacing."""
    steps = list(plan.steps)
    begun = [u for u in steps if u.split]
    inproc = [u for u in steps if not u.split]
    S0, H, FLAG, cbs, ex, pace = _hooks(plan)

    def run_steps(k0: int, k1: int) -> int:
        for k in range(k0, k1):
            t_ns = S0 + k * H
            t = t_ns / NS
            if pace is not None:
                pace(t_ns)
            due = [u for u in steps if u.rate.m == 1 or u.rate.due(k)]
            for u in due:
                _set(u, k, t, t_ns)
            for u in begun:
                if u in due:
                    u.unit.step_begin(t_ns, u.rate.step_ns(k))
            for u in inproc:
                if u in due:
                    _step(u, k, t, t_ns)
            for u in begun:
                if u in due:
                    u.unit.step_end()
            for u in steps:
                if u.rate.m == 1 or u.rate.ends(k):
                    _get(u, t_ns + H)
            for cb in cbs:
                if cb(ex, t_ns + H):
                    FLAG[0] = 2
            if FLAG[0]:
                return k + 1
        return k1

    return run_steps
