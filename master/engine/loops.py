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
    if all(s.capi is not None and not s.sums for s in plan.steps):
        return _gauss_seidel_fmus(plan)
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


def _gauss_seidel_fmus(plan: StepPlan) -> RunSteps:
    """:func:`gauss_seidel_fast` when every unit is an FMU (C calls) and no input sums: the leanest loop."""
    units = [(tuple(s.copies), s.ibuf, s.obuf, s.ni, s.no, s.capi.component, s.capi.set_real, s.capi.do_step,
              s.capi.get_real, s.capi.in_vr, s.capi.out_vr, s.capi.error) for s in plan.steps]
    S0, H, FLAG = plan.start_ns, plan.h_ns, plan.flag
    hs = H / NS

    def run_steps(k0: int, k1: int) -> int:
        for k in range(k0, k1):
            t_ns = S0 + k * H
            t = t_ns / NS
            for copies, I, O, ni, no, C, SR, DS, GR, VI, VO, E in units:
                for j, src, si in copies:
                    I[j] = src[si]
                if ni and (s := SR(C, VI, ni, I)) > 1:
                    raise E("fmi2SetReal", s, t_ns)
                if (s := DS(C, t, hs, 0)) > 1:
                    raise E("fmi2DoStep", s, t_ns)
                if no and (s := GR(C, VO, no, O)) > 1:
                    raise E("fmi2GetReal", s, t_ns + H)
            if FLAG[0]:
                return k + 1
        return k1

    return run_steps


def jacobi_fast(plan: StepPlan) -> RunSteps:
    """Every unit's inputs sampled at ``t``, then all step, then all outputs are read."""
    if all(s.capi is not None and not s.sums for s in plan.steps):
        return _jacobi_fmus(plan)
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


def _jacobi_fmus(plan: StepPlan) -> RunSteps:
    """:func:`jacobi_fast` when every unit is an FMU (C calls) and no input sums: flat lists per phase."""
    copies = [(s.ibuf, j, src, si) for s in plan.steps for j, src, si in s.copies]
    sets = [(s.ibuf, s.ni, s.capi.component, s.capi.set_real, s.capi.in_vr, s.capi.error)
            for s in plan.steps if s.ni]
    steps = [(s.capi.component, s.capi.do_step, s.capi.error) for s in plan.steps]
    gets = [(s.obuf, s.no, s.capi.component, s.capi.get_real, s.capi.out_vr, s.capi.error)
            for s in plan.steps if s.no]
    S0, H, FLAG = plan.start_ns, plan.h_ns, plan.flag
    hs = H / NS

    def run_steps(k0: int, k1: int) -> int:
        for k in range(k0, k1):
            t_ns = S0 + k * H
            t = t_ns / NS
            for I, j, src, si in copies:
                I[j] = src[si]
            for I, ni, C, SR, VI, E in sets:
                if (s := SR(C, VI, ni, I)) > 1:
                    raise E("fmi2SetReal", s, t_ns)
            for C, DS, E in steps:
                if (s := DS(C, t, hs, 0)) > 1:
                    raise E("fmi2DoStep", s, t_ns)
            for O, no, C, GR, VO, E in gets:
                if (s := GR(C, VO, no, O)) > 1:
                    raise E("fmi2GetReal", s, t_ns + H)
            if FLAG[0]:
                return k + 1
        return k1

    return run_steps


# ------------------------------------------------------------------ general loops
def hooks(plan: StepPlan):
    return plan.start_ns, plan.h_ns, plan.K, plan.flag, tuple(plan.callbacks), plan.execution, plan.pace


def _feed(sums, man_in, I, t):
    """Inputs beyond plain copies: sums, then the manipulators (an unconnected input keeps its start value)."""
    for j, terms in sums:
        I[j] = sum([b[i] for b, i in terms])
    for j, src, si, fns in man_in:
        v = src[si] if src is not None else si
        for fn in fns:
            v = fn(t, v)
        I[j] = v


def run_callbacks(cbs, ex, t_end_ns: int, FLAG) -> None:
    """``cb(execution, t_end_ns)`` after every step; a true return stops the run (flag 2)."""
    for cb in cbs:
        if cb(ex, t_end_ns):
            FLAG[0] = 2


def override_outputs(man_out, O, t_end):
    for j, fns in man_out:
        v = O[j]
        for fn in fns:
            v = fn(t_end, v)
        O[j] = v


def gauss_seidel_general(plan: StepPlan) -> RunSteps:
    """Gauss-Seidel with multi-rate schedules, manipulators, callbacks and pacing."""
    units = [s.general_tuple() for s in plan.steps]
    S0, H, K, FLAG, cbs, ex, pace = hooks(plan)

    def run_steps(k0: int, k1: int) -> int:
        for k in range(k0, k1):
            t_ns = S0 + k * H
            t = t_ns / NS
            if pace is not None:
                pace(t_ns)
            for (copies, sums, man_in, man_out, I, O, ni, no, C, SR, DS, GR, VI, VO, E, U, m, trunc, k_last,
                 hs, hn, hls, hln) in units:
                if m == 1 or k % m == 0:
                    for j, src, si in copies:
                        I[j] = src[si]
                    if sums or man_in:
                        _feed(sums, man_in, I, t)
                    if trunc and k == k_last:
                        hs, hn = hls, hln
                    if DS is None:
                        if ni:
                            U.set_inputs(I)
                        U.step(t_ns, hn)
                    else:
                        if ni and (s := SR(C, VI, ni, I)) > 1:
                            raise E("fmi2SetReal", s, t_ns)
                        if (s := DS(C, t, hs, 0)) > 1:
                            raise E("fmi2DoStep", s, t_ns)
                if m == 1 or (k + 1) % m == 0 or (trunc and k + 1 == K):
                    if no:
                        if GR is None:
                            O[:] = U.get_outputs()
                        elif (s := GR(C, VO, no, O)) > 1:
                            raise E("fmi2GetReal", s, t_ns + H)
                    if man_out:
                        override_outputs(man_out, O, (t_ns + H) / NS)
            if cbs:
                run_callbacks(cbs, ex, t_ns + H, FLAG)
            if FLAG[0]:
                return k + 1
        return k1

    return run_steps


def jacobi_general(plan: StepPlan) -> RunSteps:
    """Jacobi with multi-rate schedules, manipulators, callbacks and pacing."""
    units = [s.general_tuple() for s in plan.steps]
    split = [s.split for s in plan.steps]
    S0, H, K, FLAG, cbs, ex, pace = hooks(plan)

    def run_steps(k0: int, k1: int) -> int:
        for k in range(k0, k1):
            t_ns = S0 + k * H
            t = t_ns / NS
            if pace is not None:
                pace(t_ns)
            due = [m == 1 or k % m == 0 for (*_, m, trunc, k_last, hs, hn, hls, hln) in units]
            for (copies, sums, man_in, man_out, I, O, ni, no, C, SR, DS, GR, VI, VO, E, U, *_), d in zip(units, due):
                if d:
                    for j, src, si in copies:
                        I[j] = src[si]
                    if sums or man_in:
                        _feed(sums, man_in, I, t)
                    if ni:
                        if SR is None:
                            U.set_inputs(I)
                        elif (s := SR(C, VI, ni, I)) > 1:
                            raise E("fmi2SetReal", s, t_ns)
            for phase in (True, False):  # isolated units start first, compute while the others step here
                for u, d, sp in zip(units, due, split):
                    if not d or sp != phase:
                        continue
                    (C, DS, E, U, m, trunc, k_last, hs, hn, hls, hln) = (u[8], u[10], u[14], u[15], *u[16:])
                    if trunc and k == k_last:
                        hs, hn = hls, hln
                    if sp:
                        U.step_begin(t_ns, hn)
                    elif DS is None:
                        U.step(t_ns, hn)
                    elif (s := DS(C, t, hs, 0)) > 1:
                        raise E("fmi2DoStep", s, t_ns)
            for u, d, sp in zip(units, due, split):
                if d and sp:
                    u[15].step_end()
            for (copies, sums, man_in, man_out, I, O, ni, no, C, SR, DS, GR, VI, VO, E, U, m, trunc, k_last,
                 *_) in units:
                if m == 1 or (k + 1) % m == 0 or (trunc and k + 1 == K):
                    if no:
                        if GR is None:
                            O[:] = U.get_outputs()
                        elif (s := GR(C, VO, no, O)) > 1:
                            raise E("fmi2GetReal", s, t_ns + H)
                    if man_out:
                        override_outputs(man_out, O, (t_ns + H) / NS)
            if cbs:
                run_callbacks(cbs, ex, t_ns + H, FLAG)
            if FLAG[0]:
                return k + 1
        return k1

    return run_steps
