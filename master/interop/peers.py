"""Drive the peer co-simulation tools (libcosim, ecos, fmpy's SSP runner) on our FMUs and SSP.

Used by ``tests/test_interop.py`` and ``benchmarks/peers.py``; see
``docs/interop.md`` for what each peer needs and does differently.  Every
runner returns a :class:`Trajectory`: the recorded variables (``unit.variable``)
on the grid ``t_k = start + k h`` (``k`` counted, never accumulated), so runs of
different tools can be compared at common sample times.

The peers are optional (the ``interop`` extra).  :func:`available` says
whether one can be used here and, if not, why.
"""
from __future__ import annotations

import os
import shutil
import stat
import subprocess
import sysconfig
import tempfile
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from vrtcosim.errors import VrtcosimError
from vrtcosim.units.api import NS

PEERS = ("libcosim", "ecos", "fmpy-ssp")

SSD_NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}


class PeerError(VrtcosimError, RuntimeError):
    """A peer could not load or run something (one line, names the peer)."""


# ---------------------------------------------------------------------- availability
def available(peer: str) -> Tuple[bool, str]:
    """(True, version) if ``peer`` can run here, else (False, why)."""
    try:
        if peer == "libcosim":
            import libcosimpy  # noqa: F401
            from libcosimpy.CosimExecution import CosimExecution  # noqa: F401  (loads libcosimc)
            return True, "libcosimpy " + _dist_version("libcosimpy")
        if peer == "ecos":
            from ecospy.lib import EcosLib  # loads libecosc.so (needs libtbb12)
            return True, f"ecospy {_dist_version('ecospy')} (ecos {EcosLib.version()})"
        if peer == "fmpy-ssp":
            from fmpy.ssp.simulation import simulate_ssp  # noqa: F401
            return True, "fmpy " + _dist_version("fmpy")
        if peer == "ecos-cli":
            ok, why = available("ecos")
            if not ok:
                return ok, why
            return True, str(ecos_cli())
    except (ImportError, OSError, PeerError) as e:  # OSError: a missing shared library (libtbb.so.12)
        hint = {"libcosim": "pip install libcosimpy (the 'interop' extra)",
                "ecos": "pip install ecospy (the 'interop' extra) and apt-get install libtbb12",
                "ecos-cli": "pip install ecospy and apt-get install libtbb12",
                "fmpy-ssp": "pip install fmpy"}.get(peer, "")
        return False, f"{peer} unavailable: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''} ({hint})"
    raise ValueError(f"unknown peer {peer!r}; known: {', '.join(PEERS + ('ecos-cli',))}")


def _dist_version(name: str) -> str:
    try:
        from importlib.metadata import version

        return version(name)
    except Exception:  # noqa: BLE001
        return "?"


def versions() -> Dict[str, str]:
    out = {}
    for p in PEERS:
        ok, v = available(p)
        out[p] = v if ok else "unavailable"
    try:
        import ctypes

        import libcosimpy

        lib = ctypes.CDLL(str(Path(libcosimpy.__file__).parent / "libcosimc" / "libcosimc.so"))

        class _V(ctypes.Structure):
            _fields_ = [("major", ctypes.c_int), ("minor", ctypes.c_int), ("patch", ctypes.c_int)]

        f = lib.cosim_libcosim_version
        f.restype = _V
        v = f()
        out["libcosim"] += f" (libcosim {v.major}.{v.minor}.{v.patch})"
    except (ImportError, AttributeError, OSError):  # no libcosimpy, or a libcosimc without the version call
        pass
    return out


# ---------------------------------------------------------------------- C hosts
def c_host_env(base: Optional[Mapping[str, str]] = None) -> Dict[str, str]:
    """Environment for running pythonfmu FMUs inside a non-Python host.

    LD_PRELOAD = this interpreter's shared libpython (pythonfmu's binary is
    not linked against it); PYTHONPATH += the folder holding numpy (the
    embedded interpreter does not see a virtual environment's site-packages).
    """
    env = dict(os.environ if base is None else base)
    env["LD_PRELOAD"] = libpython_path()
    import numpy

    site = str(Path(numpy.__file__).resolve().parent.parent)
    env["PYTHONPATH"] = site + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def clean_env(**extra: str) -> Dict[str, str]:
    """What ``env -i PATH=/usr/bin:/bin HOME=$HOME`` gives a C host, plus ``extra``."""
    env = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/")}
    env.update(extra)
    return env


def own_prefix_env(prefix: Optional[str] = None) -> Dict[str, str]:
    """The own-prefix recipe: a clean environment with LD_LIBRARY_PATH=<prefix>/lib and PYTHONHOME=<prefix>.

    ``prefix`` defaults to this interpreter's base prefix (a venv's python lives in another prefix).
    """
    import sys

    prefix = str(prefix or sys.base_prefix)
    return clean_env(LD_LIBRARY_PATH=str(Path(prefix) / "lib"), PYTHONHOME=prefix)


def libpython_path() -> str:
    """Absolute path of this interpreter's shared libpython (raises PeerError if it is static)."""
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        raise PeerError("this Python is statically linked (Py_ENABLE_SHARED=0): there is no libpython to preload "
                        "into a C host")
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    for name in (sysconfig.get_config_var("INSTSONAME"), sysconfig.get_config_var("LDLIBRARY")):
        if name and (Path(libdir) / name).is_file():
            return str(Path(libdir) / name)
    raise PeerError(f"libpython not found in {libdir!r} (INSTSONAME={sysconfig.get_config_var('INSTSONAME')!r})")


def ecos_cli() -> Path:
    """The ``ecos`` command-line tool shipped in the ecospy wheel, made executable.

    The wheel stores it without the exec bit; if we may not chmod it in place,
    an executable copy is made in a temporary folder.
    """
    import ecospy

    exe = Path(ecospy.__file__).parent / "binaries" / "ecos"
    if not exe.is_file():
        raise PeerError(f"ecospy ships no ecos binary at {exe}")
    if os.access(exe, os.X_OK):
        return exe
    try:
        exe.chmod(exe.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
        return exe
    except OSError:
        d = Path(tempfile.mkdtemp(prefix="vrtcosim_ecos_"))
        copy = d / "ecos"
        shutil.copy2(exe, copy)
        copy.chmod(0o755)
        return copy


# ---------------------------------------------------------------------- SSP as the peers see it
@dataclass
class SspView:
    """What the peers read from an SSP archive (parsed namespace-aware, checked prefix-literal)."""

    name: str
    components: Dict[str, str]  # name -> source (path in the archive)
    connections: List[Tuple[str, str, str, str]]
    connectors: Dict[str, Dict[str, str]]  # component -> connector -> kind
    bindings: Dict[str, Dict[str, Any]]  # component -> FMU variable -> typed value (first binding)
    binding_set_names: Dict[str, str]  # component -> ParameterSet name of the first binding
    start: float = 0.0
    stop: Optional[float] = None
    osp_step: Optional[float] = None
    problems: List[str] = field(default_factory=list)  # things a prefix-literal parser would trip on

    @property
    def parameter_set_name(self) -> Optional[str]:
        names = set(self.binding_set_names.values())
        return names.pop() if len(names) == 1 else None


def _typed(kind: str, text: Optional[str]):
    if text is None:
        return None
    if kind == "Real":
        return float(text)
    if kind == "Integer":
        return int(text)
    if kind == "Enumeration":  # SSP 1.0: the item's name (an integer where a tool wrote one)
        return int(text) if text.strip().lstrip("+-").isdigit() else text
    if kind == "Boolean":
        return text.strip().lower() in ("true", "1")
    return text


def _parameter_set(pset_el) -> Tuple[str, Dict[str, Any]]:
    vals: Dict[str, Any] = {}
    for p in pset_el.findall("ssv:Parameters/ssv:Parameter", SSD_NS):
        for kind in ("Real", "Integer", "Boolean", "String", "Enumeration"):
            v = p.find(f"ssv:{kind}", SSD_NS)
            if v is not None:
                vals[p.get("name")] = _typed(kind, v.get("value"))
                break
    return pset_el.get("name") or "", vals


def read_ssp(path) -> SspView:
    """Parse an SSP archive the way the peers use it (components, connections, first bindings, step)."""
    from lxml import etree

    path = Path(path)
    try:
        zf = zipfile.ZipFile(path)
    except (OSError, zipfile.BadZipFile) as e:
        raise PeerError(f"{path}: not an SSP archive ({e})") from None
    with zf:
        names = set(zf.namelist())
        if "SystemStructure.ssd" not in names:
            raise PeerError(f"{path}: no SystemStructure.ssd at the archive root")
        raw = zf.read("SystemStructure.ssd")
        root = etree.fromstring(raw)
        problems = []
        # libcosim and ecos match prefixed names literally
        for pfx, uri in (("ssd", SSD_NS["ssd"]), ("ssc", SSD_NS["ssc"]), ("ssv", SSD_NS["ssv"])):
            for el in root.iter():
                if isinstance(el.tag, str) and el.tag.startswith("{%s}" % uri) and el.prefix != pfx:
                    problems.append(f"element {el.tag} uses prefix {el.prefix!r}, not {pfx!r}")
                    break
        if root.get("version") != "1.0":
            problems.append(f"version={root.get('version')!r} (ecos needs '1.0')")
        system = root.find("ssd:System", SSD_NS)
        comps, conns, connectors, bindings, set_names = {}, [], {}, {}, {}
        for c in system.findall("ssd:Elements/ssd:Component", SSD_NS):
            name = c.get("name")
            comps[name] = c.get("source")
            connectors[name] = {k.get("name"): k.get("kind")
                                for k in c.findall("ssd:Connectors/ssd:Connector", SSD_NS)}
            pb = c.findall("ssd:ParameterBindings/ssd:ParameterBinding", SSD_NS)
            if pb:
                first = pb[0]
                src = first.get("source")
                if src:
                    if src not in names:
                        problems.append(f"component {name}: binding source {src!r} not in the archive")
                        continue
                    pset = etree.fromstring(zf.read(src))
                else:
                    pset = first.find("ssd:ParameterValues/ssv:ParameterSet", SSD_NS)
                if pset is not None:
                    set_names[name], bindings[name] = _parameter_set(pset)
        for k in system.findall("ssd:Connections/ssd:Connection", SSD_NS):
            conns.append((k.get("startElement"), k.get("startConnector"), k.get("endElement"), k.get("endConnector")))
        de = root.find("ssd:DefaultExperiment", SSD_NS)
        start, stop, step = 0.0, None, None
        if de is not None:
            start = float(de.get("startTime", 0.0))
            stop = float(de.get("stopTime")) if de.get("stopTime") is not None else None
            fs = de.find("ssd:Annotations/ssc:Annotation[@type='com.opensimulationplatform']/osp:Algorithm/"
                         "osp:FixedStepAlgorithm", SSD_NS)
            if fs is not None:
                step = float(fs.get("baseStepSize"))
        return SspView(root.get("name") or "", comps, conns, connectors, bindings, set_names, start, stop, step,
                       problems)


# ---------------------------------------------------------------------- results
@dataclass
class Trajectory:
    """Recorded values at t_k = start + k h for the steps ``k`` (``k[0]`` may be 0 or 1)."""

    tool: str
    h: float
    start: float
    k: np.ndarray
    values: Dict[str, np.ndarray]
    wall_time: float = float("nan")  # seconds spent stepping
    steps: int = 0

    @property
    def time(self) -> np.ndarray:
        return self.start + self.k * self.h

    def at(self, var: str, k: np.ndarray) -> np.ndarray:
        """Values of ``var`` at the steps ``k`` (every one must have been recorded)."""
        idx = np.searchsorted(self.k, k)
        if np.any(idx >= len(self.k)) or np.any(self.k[np.minimum(idx, len(self.k) - 1)] != k):
            raise PeerError(f"{self.tool}: {var} not recorded at every requested step")
        return self.values[var][idx]


def common_steps(*trajs: Trajectory, every: int = 1) -> np.ndarray:
    """The steps recorded by all trajectories (multiples of ``every``)."""
    ks = None
    for t in trajs:
        ks = set(t.k.tolist()) if ks is None else ks & set(t.k.tolist())
    out = np.array(sorted(k for k in ks if k % every == 0), dtype=np.int64)
    return out


def _n_steps(start: float, stop: float, h: float) -> int:
    n = (round(stop * NS) - round(start * NS)) / round(h * NS)
    if abs(n - round(n)) > 1e-9:
        raise PeerError(f"stop - start = {stop - start} s is not a whole number of steps of {h} s")
    return int(round(n))


def _split(var: str) -> Tuple[str, str]:
    unit, _, name = var.partition(".")
    if not name:
        raise PeerError(f"record variable {var!r} must be 'unit.variable'")
    return unit, name


# ---------------------------------------------------------------------- our master
def run_vrtcosim(ssp_or_system, stop: float, h: float, record: Sequence[str], algorithm: str = "jacobi",
                 every: int = 1, **kwargs) -> Trajectory:
    """Our master on an SSP file (through ``vrtcosim.ssp.load_ssp``) or a System."""
    from vrtcosim.engine.execution import Execution

    system = ssp_or_system
    if isinstance(ssp_or_system, (str, os.PathLike)):
        from vrtcosim.ssp import load_ssp

        system = load_ssp(ssp_or_system)
    start = float(system.experiment.start if system.experiment else 0.0)
    n = _n_steps(start, stop, h)
    ex = Execution(system, stop=stop, step=h, algorithm=algorithm, record=list(record), interval=h * every,
                   handle_sigint=False, **kwargs)
    try:
        t0 = time.perf_counter()
        res = ex.run()
        wall = time.perf_counter() - t0
    finally:
        ex.close()
    k = np.rint((res["time"] - start) / h).astype(np.int64)
    return Trajectory("vrtcosim", h, start, k, {v: np.asarray(res[v], dtype=float) for v in record}, wall, n)


# ---------------------------------------------------------------------- libcosim
def _libcosim_quiet():
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.ERROR)


def _libcosim_record(ex, record: Sequence[str]):
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimObserver import CosimObserver

    slaves = {s.name.decode(): s.index for s in ex.slave_infos()}
    refs = []
    for var in record:
        unit, name = _split(var)
        if unit not in slaves:
            raise PeerError(f"libcosim: no slave {unit!r} (has {', '.join(sorted(slaves))})")
        vrs = {v.name.decode(): v.reference for v in ex.slave_variables(slaves[unit])}
        if name not in vrs:
            raise PeerError(f"libcosim: slave {unit!r} has no variable {name!r}")
        refs.append((var, slaves[unit], vrs[name]))
    obs = None
    if refs:
        obs = CosimObserver.create_time_series()
        ex.add_observer(obs)
        for _, idx, vr in refs:
            obs.start_time_series(idx, vr, CosimVariableType.REAL)
    return obs, refs


def _libcosim_read(obs, refs, n: int, start_ns: int, h_ns: int, tool="libcosim"):
    values, kk = {}, None
    for var, idx, vr in refs:
        ts, steps, vals = [], [], []
        frm = 0
        while frm <= n:
            t_, s_, v_ = obs.time_series_real_samples(idx, vr, frm, min(n + 1 - frm, 100000))
            if not s_:
                break
            ts += list(t_)
            steps += list(s_)
            vals += list(v_)
            frm = steps[-1] + 1
        k = np.asarray(steps, dtype=np.int64)
        t = np.asarray(ts, dtype=np.int64)
        if np.any(t != start_ns + k * h_ns):
            raise PeerError(f"{tool}: sample times are not on the step grid")
        values[var] = np.asarray(vals, dtype=float)
        kk = k if kk is None else kk
        if len(k) != len(kk) or np.any(k != kk):
            raise PeerError(f"{tool}: variables recorded at different steps")
    return kk, values


def run_libcosim_ssp(ssp, stop: float, h: Optional[float], record: Sequence[str] = ()) -> Trajectory:
    """libcosim on an SSP; ``h=None`` takes the step from the SSP's OSP annotation.

    libcosim dies with SIGSEGV on an SSP without that annotation unless a step
    is given, so ``h=None`` is refused here when the annotation is missing.
    """
    from libcosimpy.CosimExecution import CosimExecution

    _libcosim_quiet()
    view = read_ssp(ssp)
    if h is None:
        if view.osp_step is None:
            raise PeerError(f"libcosim: {ssp} has no OSP FixedStepAlgorithm annotation and no step was given "
                            f"(libcosim would crash)")
        step_ns = round(view.osp_step * NS)
    else:
        step_ns = round(h * NS)
    ex = CosimExecution.from_ssp_file(str(ssp), step_size=None if h is None else step_ns)
    return _libcosim_run(ex, view.start, stop, step_ns, record)


def run_libcosim_fmus(fmus: Mapping[str, Any], stop: float, h: float, record: Sequence[str] = (),
                      connections: Sequence[Tuple[str, str]] = (),
                      start_values: Optional[Mapping[str, Mapping[str, Any]]] = None) -> Trajectory:
    """libcosim on FMUs added one by one (``fmus``: instance name -> path)."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimSlave import CosimLocalSlave

    _libcosim_quiet()
    step_ns = round(h * NS)
    ex = CosimExecution.from_step_size(step_ns)
    idx, vrs, types = {}, {}, {}
    for name, path in fmus.items():
        i = ex.add_local_slave(CosimLocalSlave(str(path), name))
        if i < 0:
            raise PeerError(f"libcosim: could not load {path}")
        idx[name] = i
        vrs[name] = {v.name.decode(): v.reference for v in ex.slave_variables(i)}
        types[name] = {v.name.decode(): v.type for v in ex.slave_variables(i)}
    for unit, vals in (start_values or {}).items():
        for var, val in vals.items():
            vr = vrs[unit][var]
            if isinstance(val, bool):
                ok = ex.boolean_initial_value(idx[unit], vr, val)
            elif isinstance(val, int):
                ok = ex.integer_initial_value(idx[unit], vr, val)
            else:
                ok = ex.real_initial_value(idx[unit], vr, float(val))
            if not ok:
                raise PeerError(f"libcosim: could not set {unit}.{var} = {val!r}")
    for src, dst in connections:
        su, sv = _split(src)
        du, dv = _split(dst)
        if not ex.connect_real_variables(idx[su], vrs[su][sv], idx[du], vrs[du][dv]):
            raise PeerError(f"libcosim: could not connect {src} -> {dst}")
    return _libcosim_run(ex, 0.0, stop, step_ns, record)


def _libcosim_run(ex, start: float, stop: float, step_ns: int, record) -> Trajectory:
    obs, refs = _libcosim_record(ex, record)
    start_ns = round(start * NS)
    n = (round(stop * NS) - start_ns) // step_ns
    t0 = time.perf_counter()
    ok = ex.simulate_until(start_ns + n * step_ns)
    wall = time.perf_counter() - t0
    if not ok:
        raise PeerError(f"libcosim: simulation failed: {ex.status()}")
    if refs:
        k, values = _libcosim_read(obs, refs, n, start_ns, step_ns)
    else:
        k, values = np.zeros(0, dtype=np.int64), {}
    return Trajectory("libcosim", step_ns / NS, start, k, values, wall, n)


# ---------------------------------------------------------------------- ecos
def _ecos_quiet():
    from ecospy.lib import EcosLib

    EcosLib.set_log_level("err")


def run_ecos_ssp(ssp, stop: float, h: float, record: Sequence[str] = (), parameter_set: Optional[str] = "auto",
                 every: int = 1) -> Trajectory:
    """ecos on an SSP.  ``parameter_set="auto"``: the name shared by the components' first bindings
    (ecos applies a set only when it is named at init); ``None``: apply none."""
    from ecospy.EcosSimulation import EcosSimulation

    _ecos_quiet()
    view = read_ssp(ssp)
    if parameter_set == "auto":
        parameter_set = view.parameter_set_name
        if view.binding_set_names and parameter_set is None:
            raise PeerError("ecos: the components' parameter sets have different names "
                            f"({sorted(set(view.binding_set_names.values()))}); ecos applies one name at init")
    sim = EcosSimulation(ssp_path=str(ssp), step_size=float(h))
    try:
        return _ecos_run(sim, view.start, stop, h, record, parameter_set, every)
    finally:
        sim.terminate()
        sim.free()


def run_ecos_fmus(fmus: Mapping[str, Any], stop: float, h: float, record: Sequence[str] = (),
                  connections: Sequence[Tuple[str, str]] = (),
                  start_values: Optional[Mapping[str, Mapping[str, Any]]] = None, every: int = 1) -> Trajectory:
    from ecospy.EcosSimulation import EcosSimulation
    from ecospy.EcosSimulationStructure import EcosSimulationStructure

    _ecos_quiet()
    ss = EcosSimulationStructure()
    for name, path in fmus.items():
        ss.add_model(name, str(path))
    for src, dst in connections:
        ss.make_real_connection(src.replace(".", "::", 1), dst.replace(".", "::", 1))
    pset = None
    if start_values:
        flat = {}
        for unit, vals in start_values.items():
            for var, val in vals.items():
                flat[f"{unit}::{var}"] = float(val) if not isinstance(val, (bool, int)) else val
        ss.add_parameter_set("vrtcosim_start", flat)
        pset = "vrtcosim_start"
    sim = EcosSimulation(structure=ss, step_size=float(h))
    try:
        return _ecos_run(sim, 0.0, stop, h, record, pset, every)
    finally:
        sim.terminate()
        sim.free()
        ss.free()


def _ecos_run(sim, start, stop, h, record, parameter_set, every) -> Trajectory:
    n = _n_steps(start, stop, h)
    if not sim.init(start_time=start, parameter_set=parameter_set):
        from ecospy.lib import EcosLib

        raise PeerError(f"ecos: init failed: {EcosLib.get_last_error()}")
    ids = [v.replace(".", "::", 1) for v in record]
    get = sim.get_real
    wall = 0.0
    if not ids:
        t0 = time.perf_counter()
        sim.step(n)
        wall = time.perf_counter() - t0
        return Trajectory("ecos", h, start, np.zeros(0, dtype=np.int64), {}, wall, n)
    rows = [[get(i) for i in ids]]
    ks = [0]
    done = 0
    while done < n:
        m = min(every, n - done)
        t0 = time.perf_counter()
        sim.step(m)
        wall += time.perf_counter() - t0
        done += m
        rows.append([get(i) for i in ids])
        ks.append(done)
    arr = np.asarray(rows, dtype=float)
    return Trajectory("ecos", h, start, np.asarray(ks, dtype=np.int64),
                      {v: arr[:, j] for j, v in enumerate(record)}, wall, n)


# ---------------------------------------------------------------------- fmpy's SSP runner
def run_fmpy_ssp(ssp, stop: float, h: float, record: Sequence[str] = (), apply_bindings: bool = True
                 ) -> Trajectory:
    """fmpy.ssp.simulate_ssp (fixed-step Jacobi).

    fmpy ignores the SSP's parameter bindings; with ``apply_bindings`` they are
    passed through its ``parameter_set`` argument (names ``component.variable``,
    Python-typed values).  Its row labelled ``time`` holds the values after the
    step starting at ``time``: they are relabelled here to step ``k + 1``.
    It records connectors only.
    """
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import Parameter, ParameterSet

    view = read_ssp(ssp)
    pset = None
    if apply_bindings and view.bindings:
        pset = ParameterSet(name="vrtcosim_bindings")
        for comp, vals in view.bindings.items():
            for var, val in vals.items():
                pset.parameters.append(Parameter(name=f"{comp}.{var}", value=val))
    n = _n_steps(view.start, stop, h)
    t0 = time.perf_counter()
    res = simulate_ssp(str(ssp), start_time=view.start, stop_time=stop, step_size=h, parameter_set=pset)
    wall = time.perf_counter() - t0
    k = np.rint((res["time"] - view.start) / h).astype(np.int64) + 1
    missing = [v for v in record if v not in res.dtype.names]
    if missing:
        raise PeerError(f"fmpy-ssp records connectors only; not recorded: {', '.join(missing)}")
    keep = k <= n  # drop fmpy's extra step, if its accumulated time fell short of stop
    return Trajectory("fmpy-ssp", h, view.start, k[keep], {v: np.asarray(res[v], float)[keep] for v in record},
                      wall, int(len(res)))


# ---------------------------------------------------------------------- ecos command line
def run_ecos_cli(path, stop: float, h: float, workdir, parameter_set: Optional[str] = None,
                 env: Optional[Mapping[str, str]] = None, timeout: float = 120.0) -> Tuple[subprocess.CompletedProcess,
                                                                                         Optional[Path]]:
    """Run ``ecos simulate`` on an FMU or SSP in ``workdir``; returns (process, csv path or None).

    ecos's CLI dies with SIGFPE below 10 steps (its progress report divides
    by steps/10), so fewer are refused here.
    """
    n = _n_steps(0.0, stop, h)
    if n < 10:
        raise PeerError(f"ecos CLI needs at least 10 steps (got {n}): it crashes with SIGFPE below that")
    cmd = [str(ecos_cli()), "simulate", "--path", str(Path(path).resolve()), "--stepSize", repr(float(h)),
           "--stopTime", repr(float(stop)), "--noParallel", "-l", "warn"]
    if parameter_set:
        cmd += ["--parameterSet", parameter_set]
    proc = subprocess.run(cmd, cwd=str(workdir), env=dict(env) if env is not None else None, capture_output=True,
                          text=True, timeout=timeout)
    csvs = sorted(Path(workdir).glob("*.csv"))
    return proc, (csvs[0] if csvs else None)


def read_ecos_csv(path) -> Dict[str, np.ndarray]:
    """ecos CSV (``iterations, time, inst::var[REAL], ...``) -> {'time': ..., 'inst.var': ...}."""
    with open(path) as f:
        header = [h.strip() for h in f.readline().split(",")]
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    out = {}
    for j, name in enumerate(header):
        key = name.split("[")[0].replace("::", ".")
        out[key] = data[:, j]
    return out
