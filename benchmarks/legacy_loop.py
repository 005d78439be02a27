"""A frozen copy of the master's former stepping loop: straight-line Python source generated per run
and ``exec()``-ed.  Kept only so that ``master_overhead.py`` can time today's plain loops against
it side by side; the engine no longer uses it.  ``generate(ex)`` takes an initialized Execution.
"""
from __future__ import annotations

from typing import Any, Dict, List

NS = 1_000_000_000


def generate(ex):
    """The stepping loop ``run_steps(k0, k1) -> k`` as straight-line code with local bindings."""
    ns: Dict[str, Any] = {"NS": NS, "FLAG": ex._flag}
    K = ex.K
    seq = [ex._plans[n] for n in ex.order]
    idx = {p.name: i for i, p in enumerate(seq)}
    man_in, man_out = ex._manip_maps()
    lines_unit: Dict[int, Dict[str, List[str]]] = {}
    for i, p in enumerate(seq):
        ns[f"U{i}"], ns[f"I{i}"], ns[f"O{i}"] = p.unit, p.ibuf, p.obuf
        m = p.m
        h_u = m * ex.h_ns
        ns[f"HN{i}"], ns[f"HS{i}"] = h_u, h_u / NS
        k_last = ((K - 1) // m) * m
        trunc = m > 1 and (K - k_last) != m
        if trunc:
            ns[f"KL{i}"] = k_last
            ns[f"HLN{i}"] = (K - k_last) * ex.h_ns
            ns[f"HLS{i}"] = (K - k_last) * ex.h_ns / NS
        copies = []
        src_of = {c.dst_var: c for c in ex.connections if c.dst_unit == p.name}
        for j, v in enumerate(p.inputs):
            c = src_of.get(v)
            fns = man_in.get((p.name, j), ())
            if c is not None:
                sp = ex._plans[c.src_unit]
                src = f"O{idx[sp.name]}[{sp.outputs.index(c.src_var)}]"
            elif fns:
                # an unconnected input keeps its start value under the override
                ns[f"B{i}_{j}"] = ex._base_inputs[(p.name, j)]
                src = f"B{i}_{j}"
            else:
                continue
            if not fns:
                copies.append(f"I{i}[{j}] = {src}")
            for q, fn in enumerate(fns):
                ns[f"MI{i}_{j}_{q}"] = fn
                copies.append(f"I{i}[{j}] = MI{i}_{j}_{q}(t, {src if q == 0 else f'I{i}[{j}]'})")
        hs = f"(HLS{i} if k == KL{i} else HS{i})" if trunc else f"HS{i}"
        hn = f"(HLN{i} if k == KL{i} else HN{i})" if trunc else f"HN{i}"
        post = []
        for (u, j), fns in man_out.items():
            if u == p.name:
                for q, fn in enumerate(fns):
                    ns[f"MO{i}_{j}_{q}"] = fn
                    post.append(f"O{i}[{j}] = MO{i}_{j}_{q}(t_end, O{i}[{j}])")
        ni, no = len(p.inputs), len(p.outputs)
        if p.capi is not None:
            a = p.capi
            ns.update({f"C{i}": a.component, f"SR{i}": a.set_real, f"DS{i}": a.do_step, f"GR{i}": a.get_real,
                       f"VI{i}": a.in_vr, f"VO{i}": a.out_vr, f"E{i}": a.error})
            set_ = [f"s = SR{i}(C{i}, VI{i}, {ni}, I{i})",
                    f"if s > 1: raise E{i}('fmi2SetReal', s, t_ns)"] if ni else []
            step_ = [f"s = DS{i}(C{i}, t, {hs}, 0)", f"if s > 1: raise E{i}('fmi2DoStep', s, t_ns)"]
            get_ = [f"s = GR{i}(C{i}, VO{i}, {no}, O{i})",
                    f"if s > 1: raise E{i}('fmi2GetReal', s, t_ns + H)"] if no else []
        else:
            set_ = [f"U{i}.set_inputs(I{i})"] if ni else []
            step_ = [f"U{i}.step(t_ns, {hn})"]
            get_ = [f"O{i}[:] = U{i}.get_outputs()"] if no else []
            if ex.algorithm == "jacobi" and hasattr(p.unit, "step_begin"):
                # isolated units: start all their steps first, collect after the in-process ones
                step_ = [f"U{i}.step_begin(t_ns, {hn})"]
                lines_unit.setdefault("_end", []).append((i, f"U{i}.step_end()"))
        due = None if m == 1 else f"k % {m} == 0"
        gdue = None if m == 1 else f"(k + 1) % {m} == 0" + (f" or k + 1 == {K}" if trunc else "")
        lines_unit[i] = {"due": due, "gdue": gdue, "set": copies + set_, "step": step_, "get": get_ + post}
    ends = lines_unit.pop("_end", [])

    body: List[str] = []

    def block(cond, stmts):
        if not stmts:
            return
        if cond is None:
            body.extend(stmts)
        else:
            body.append(f"if {cond}:")
            body.extend("    " + s for s in stmts)

    if ex.algorithm == "jacobi":
        for i in range(len(seq)):
            block(lines_unit[i]["due"], lines_unit[i]["set"])
        begun = [i for i, _ in ends]
        for i in begun:  # isolated units compute in their processes while the others step here
            block(lines_unit[i]["due"], lines_unit[i]["step"])
        for i in range(len(seq)):
            if i not in begun:
                block(lines_unit[i]["due"], lines_unit[i]["step"])
        for i, end in ends:
            block(lines_unit[i]["due"], [end])
        for i in range(len(seq)):
            block(lines_unit[i]["gdue"], lines_unit[i]["get"])
    else:
        for i in range(len(seq)):
            L = lines_unit[i]
            if L["due"] == L["gdue"]:
                block(L["due"], L["set"] + L["step"] + L["get"])
            else:
                block(L["due"], L["set"] + L["step"])
                block(L["gdue"], L["get"])
    for q, cb in enumerate(ex.callbacks):
        ns[f"CB{q}"] = cb
        ns["EX"] = ex
        body.append(f"if CB{q}(EX, t_end): FLAG[0] = 2")
    pace = []
    if ex._pacer is not None:
        ns["PACE"] = ex._pacer.wait
        pace = ["PACE(t_ns)"]
    ns["S0"], ns["H"] = ex.start_ns, ex.h_ns
    need_tend = any("t_end" in s for s in body)
    head = ["t_ns = S0 + k * H", "t = t_ns / NS"] + (["t_end = t_ns + H"] if need_tend else []) + pace
    names = sorted(k for k in ns)
    src = [f"def run_steps(k0, k1, {', '.join(f'{n}={n}' for n in names)}):",
           "    for k in range(k0, k1):"]
    src += ["        " + s for s in head + body]
    src += ["        if FLAG[0]:", "            return k + 1", "    return k1"]
    # the recorder
    cols = []
    for r in ex.record:
        u, v, var = ex._var(r, "recorded variable")
        p = ex._plans[u]
        i = idx[u]
        if var.causality == "input":
            cols.append(f"I{i}[{p.inputs.index(v)}]")
        else:
            cols.append(f"O{i}[{p.outputs.index(v)}]")
    ns["ROWS"] = ex._rows
    rec_names = sorted({c.split("[")[0] for c in cols} | {"ROWS", "NS"})
    src += ["", f"def record(t_ns, {', '.join(f'{n}={n}' for n in rec_names)}):",
            f"    ROWS.append((t_ns / NS, {''.join(c + ', ' for c in cols)}))"]
    code = "\n".join(src) + "\n"
    ex.generated_source = code
    glb = dict(ns)
    exec(compile(code, f"<vrtcosim step loop {ex.system.name}>", "exec"), glb)
    return glb["run_steps"], glb["record"]
