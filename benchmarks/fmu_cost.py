"""FMU step cost against the pythonfmu floor: set + doStep + get per communication step, per unit.

For each of the four units three FMUs are built through the project's own build (the same
modelDescription completion and binary patch as the real FMUs), with the unit's inputs and outputs:

* ``plain``: a plain pythonfmu slave (registered attributes, ``do_step`` returns at once): the floor;
* ``glue``:  our FMI glue (``fmus/common/glue.py``) around an empty model (outputs 0);
* ``ours``:  the unit's FMU as built from ``fmus/``;
* ``old``:   with ``--compare OLD_FMU_DIR``, the FMUs found there (an older build).

All are loaded in this one process and driven through their raw C functions (fmi2SetReal /
fmi2DoStep / fmi2GetReal on preallocated ctypes arrays) at a 1 ms step, with the inputs a closed
loop of the default system gives them (recorded once from the physics units).  The variants run
interleaved in chunks of ``--chunk`` steps, their order rotating from chunk to chunk; the figure per
variant is the median over chunks of the process CPU time per step.  Printed: the table, the glue's
and the physics' own µs per unit, the system ratio against the plain null FMUs, the machine load.

    python benchmarks/fmu_cost.py [--steps N] [--chunk N] [--compare OLD_FMU_DIR] [--keep DIR]
"""
from __future__ import annotations

import argparse
import gc
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

from vrtcosim.units.api import NS
from vrtcosim_fmus import UNITS

ROOT = Path(__file__).resolve().parent.parent

PLAIN_TEMPLATE = '''"""A null FMU: plain pythonfmu attributes, do_step returns at once (benchmark floor)."""
from pythonfmu import Fmi2Slave, Fmi2Causality, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Initial

from ..common.glue import Var, pin_entry_module

SPEC = {spec}


class {cls}(Fmi2Slave):
    SPEC = SPEC
    DESCRIPTION = "null FMU (plain pythonfmu) with the inputs and outputs of the {unit}"
    DEFAULT_EXPERIMENT = (0.0, 1.0, 0.001)
    author = "vrtcosim benchmark"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        pin_entry_module(kwargs.get("resources"))
        for v in SPEC:
            setattr(self, v.name, 0.0)
            kw = dict(causality=getattr(Fmi2Causality, v.causality), variability=Fmi2Variability.continuous)
            if v.causality == "output":
                kw["initial"] = Fmi2Initial.calculated
            self.register_variable(Real(v.name, **kw))

    def do_step(self, current_time, step_size):
        return True
'''

GLUE_TEMPLATE = '''"""A null FMU: our glue around an empty model (outputs 0): the glue's own cost."""
from ..common.glue import Var, VrtSlave

SPEC = {spec}
_OUTS = tuple(v.name for v in SPEC if v.causality == "output")


class _Empty:
    OUTPUTS = _OUTS
    NUMPY_FREE = True

    def validate(self):
        pass

    def initialize(self, t0, inputs):
        pass

    def step(self, t, h, inputs):
        pass

    def output_list(self, inputs):
        return [0.0] * len(_OUTS)

    def outputs(self, inputs):
        return dict.fromkeys(_OUTS, 0.0)

    def derived(self):
        return {{}}

    def get_state(self):
        return {{}}

    def set_state(self, state):
        pass


class {cls}(VrtSlave):
    SPEC = SPEC
    DESCRIPTION = "null FMU (vrtcosim glue, empty model) with the inputs and outputs of the {unit}"
    DEFAULT_EXPERIMENT = (0.0, 1.0, 0.001)

    @staticmethod
    def make_model(params):
        return _Empty()
'''


def _io_spec(unit):
    """The unit's inputs and outputs (glue Vars, dependencies kept), no parameters."""
    from vrtcosim.units.python import slave_class

    return tuple(v for v in slave_class(unit).SPEC if v.causality in ("input", "output"))


def build_nulls(out_dir: Path) -> dict:
    """Build the plain and glue null FMUs of every unit into out_dir; {(kind, unit): path}.

    The null models are registered as any model from outside the product is (a module holding
    ``VRTCOSIM_MODELS``, named by the variable), then built by the project's own build."""
    import vrtcosim.fmu_build.build as B
    from vrtcosim.units import models as M

    src = Path(tempfile.mkdtemp(prefix="vrtcosim_null_src_"))
    registering = f"vrtnull_models_{os.getpid()}"
    entries = []
    names = {}
    for unit in UNITS:
        spec = "(\n    " + ",\n    ".join(repr(v) for v in _io_spec(unit)) + ",\n)"
        for kind, tmpl in (("plain", PLAIN_TEMPLATE), ("glue", GLUE_TEMPLATE)):
            folder = f"null{kind}_{unit}"
            cls = f"Null{kind.capitalize()}{M.MODELS[unit]}"
            (src / folder).mkdir()
            (src / folder / "__init__.py").write_text("")
            (src / folder / "slave.py").write_text(tmpl.format(spec=spec, cls=cls, unit=unit))
            entries.append(f"Model({folder!r}, {cls!r}, HERE / {folder!r})")
            names[(kind, unit)] = folder
    (src / f"{registering}.py").write_text(
        "from pathlib import Path\nfrom vrtcosim.units.models import Model\nHERE = Path(__file__).parent\n"
        f"VRTCOSIM_MODELS = [{', '.join(entries)}]\n")
    saved = os.environ.get(M.ENV_VAR)
    os.environ[M.ENV_VAR] = ",".join(filter(None, [saved, registering]))
    sys.path.insert(0, str(src))
    out = {}
    try:
        for (kind, unit), folder in names.items():
            out[(kind, unit)] = B.build_unit(folder, out_dir, validate=False)
    finally:
        if saved is None:
            os.environ.pop(M.ENV_VAR, None)
        else:
            os.environ[M.ENV_VAR] = saved
        sys.path.remove(str(src))
        shutil.rmtree(src, ignore_errors=True)
    return out


def record_inputs(n_steps: int, h: float) -> dict:
    """{unit: [[input values] per step]}: what the default closed loop feeds each unit (physics units)."""
    from vrtcosim.design import Design, default_system
    from vrtcosim.engine.execution import simulate
    from vrtcosim.units.python import physics_system

    system = physics_system(default_system(ROOT / "build" / "fmus", Design()))
    ins = {u: [v.name for v in _io_spec(u) if v.causality == "input"] for u in UNITS}
    srcs = {}
    for c in system.connections:
        srcs[(c.dst_unit, c.dst_var)] = f"{c.src_unit}.{c.src_var}"
    rec = sorted({s for s in srcs.values()})
    res = simulate(system, stop=n_steps * h, step=h, record=rec, interval=h)
    out = {}
    for u, names in ins.items():
        cols = []
        for nm in names:
            s = srcs.get((u, nm))
            if s is None:  # an unconnected input: its start value
                start = next(v.start for v in _io_spec(u) if v.name == nm)
                cols.append([float(start)] * n_steps)
            else:
                cols.append([float(x) for x in res[s][:n_steps]])
        out[u] = [list(r) for r in zip(*cols)] if cols else [[] for _ in range(n_steps)]
    return out


class Driver:
    """One FMU instance driven through its raw C functions with replayed inputs."""

    def __init__(self, name, path, unit, inputs, h):
        from vrtcosim.units.fmu import FmuUnit

        spec = _io_spec(unit)
        self.u = FmuUnit(name, path)
        self.u.setup({}, 0, None)
        self.u.bind([v.name for v in spec if v.causality == "input"],
                    [v.name for v in spec if v.causality == "output"])
        self.u.exit_initialization()
        self.api = self.u.c_api()
        if self.api is None:
            raise RuntimeError(f"{path}: no raw C access (not all bound values Real?)")
        self.inputs, self.h, self.h_ns, self.k = inputs, h, int(round(h * NS)), 0

    def advance(self, k_end):
        a = self.api
        c, SR, DS, GR = a.component, a.set_real, a.do_step, a.get_real
        vi, ib, vo, ob = a.in_vr, a.in_buf, a.out_vr, a.out_buf
        ni, no = len(ib), len(ob)
        h, h_ns, inputs = self.h, self.h_ns, self.inputs
        n = len(inputs)
        for k in range(self.k, k_end):
            t = k * h_ns / 1e9
            if ni:
                ib[:] = inputs[k % n]
                SR(c, vi, ni, ib)
            if DS(c, t, h, 0) > 1:
                raise RuntimeError(f"{self.u.name}: fmi2DoStep failed at t={t}")
            GR(c, vo, no, ob)
        self.k = k_end

    def close(self):
        self.u.terminate()
        self.u.free()


def measure(variants, steps, chunk):
    """{variant: median CPU µs per step over chunks}, chunks interleaved, order rotating."""
    names = list(variants)
    per = {nm: [] for nm in names}
    gc.collect()
    gc.disable()
    try:
        for j, k0 in enumerate(range(0, steps, chunk)):
            k1 = min(steps, k0 + chunk)
            for nm in names[j % len(names):] + names[:j % len(names)]:
                c0 = time.process_time()
                variants[nm].advance(k1)
                per[nm].append((time.process_time() - c0) / (k1 - k0) * 1e6)
    finally:
        gc.enable()
    return {nm: statistics.median(v) for nm, v in per.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=60000, help="steps per variant (default 60000, 1 ms each)")
    ap.add_argument("--chunk", type=int, default=500, help="steps per chunk (default 500)")
    ap.add_argument("--compare", metavar="OLD_FMU_DIR", help="also run the FMUs in this folder (an older build)")
    ap.add_argument("--fmu-dir", default=None, help="our FMUs (default: build them into a temporary folder)")
    ap.add_argument("--keep", metavar="DIR", help="keep the null FMUs in DIR")
    args = ap.parse_args(argv)
    if args.steps < 1 or args.chunk < 1:
        ap.error("--steps and --chunk must be >= 1")
    from vrtcosim.fmu_build.build import build_unit
    from vrtcosim.units.models import MODELS

    old_dir = None
    if args.compare:
        old_dir = Path(args.compare)
        missing = [MODELS[u] + ".fmu" for u in UNITS if not (old_dir / f"{MODELS[u]}.fmu").is_file()]
        if missing:
            print(f"error: --compare {args.compare}: no {', '.join(missing)} there", file=sys.stderr)
            return 2
    h = 1e-3
    tmp = Path(tempfile.mkdtemp(prefix="vrtcosim_fmu_cost_"))
    try:
        null_dir = Path(args.keep) if args.keep else tmp / "null"
        nulls = build_nulls(null_dir)
        ours_dir = Path(args.fmu_dir) if args.fmu_dir else tmp / "ours"
        paths = {}
        for u in UNITS:
            p = ours_dir / f"{MODELS[u]}.fmu"
            paths[("ours", u)] = p if p.is_file() else build_unit(u, ours_dir, validate=False)
            paths[("plain", u)], paths[("glue", u)] = nulls[("plain", u)], nulls[("glue", u)]
            if old_dir:
                paths[("old", u)] = old_dir / f"{MODELS[u]}.fmu"
        inputs = record_inputs(min(args.steps, 20000), h)
        load0 = os.getloadavg()
        kinds = ["plain", "glue", "ours"] + (["old"] if old_dir else [])
        drivers = {}
        for i, (kind, u) in enumerate(sorted(paths, key=lambda x: (x[1], x[0]))):
            drivers[(kind, u)] = Driver(f"{kind}_{u}", paths[(kind, u)], u, inputs[u], h)
        # warm-up (first calls, caches), then the measurement
        for d in drivers.values():
            d.advance(min(200, args.steps))
            d.k = 0
        res = measure(drivers, args.steps, args.chunk)
        load1 = os.getloadavg()
        for d in drivers.values():
            d.close()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"FMU step cost (set + doStep + get, CPU µs per 1 ms step, median of {args.steps // args.chunk} "
          f"interleaved chunks of {args.chunk}); {time.strftime('%Y-%m-%d %H:%M', time.gmtime())} UTC, "
          f"{os.cpu_count()} CPUs, load average {load0[0]:.2f} -> {load1[0]:.2f}")
    hdr = "| unit | ours | glue + empty model | plain null | ratio ours/plain | glue only | physics only |"
    if old_dir:
        hdr += " old | new/old |"
    print(hdr)
    print("|" + "---|" + "--:|" * (hdr.count("|") - 2))
    tot = {k: 0.0 for k in kinds}
    for u in UNITS:
        r = {k: res[(k, u)] for k in kinds}
        for k in kinds:
            tot[k] += r[k]
        line = (f"| {u} | {r['ours']:.1f} | {r['glue']:.1f} | {r['plain']:.1f} | {r['ours'] / r['plain']:.2f} | "
                f"{r['glue'] - r['plain']:.1f} | {r['ours'] - r['glue']:.1f} |")
        if old_dir:
            line += f" {r['old']:.1f} | {r['ours'] / r['old']:.2f} |"
        print(line)
    line = (f"| system | {tot['ours']:.1f} | {tot['glue']:.1f} | {tot['plain']:.1f} | "
            f"**{tot['ours'] / tot['plain']:.2f}** | {tot['glue'] - tot['plain']:.1f} | {tot['ours'] - tot['glue']:.1f} |")
    if old_dir:
        line += f" {tot['old']:.1f} | {tot['ours'] / tot['old']:.2f} |"
    print(line)
    worst = max(UNITS, key=lambda u: res[("ours", u)] / res[("plain", u)])
    print(f"system ratio {tot['ours'] / tot['plain']:.2f} (target <= 2.0); worst unit {worst} "
          f"{res[('ours', worst)] / res[('plain', worst)]:.2f} (target <= 2.5)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
