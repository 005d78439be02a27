"""The FMUs and the exported SSP in the peers: libcosim, ecos, fmpy's SSP runner (docs/interop.md).

Every comparison is with our master under the same algorithm (Jacobi) and the
same step, at common sample times t_k = k h (the peers differ on the first
row, the last step and how they label rows; see vrtcosim.interop.peers).

Tolerances.  Most runs use h = 2**-9 s = 1953125 ns: a step that is exact both
in binary floating point and in integer nanoseconds, so ecos's and fmpy's
accumulated float time, libcosim's nanosecond clock and our ``t_ns / 1e9`` are
all the same numbers.  Then every tool feeds every FMU bit-identical inputs at
bit-identical times, and the trajectories must agree to the last bit: the
tolerance is 4 ulp of the signal's largest magnitude, room only for a
different order of the same float operations.  One test runs the default
1 ms step, where ecos and fmpy accumulate time in floats (after k steps
|t_k - k h| <= k eps t_k, about 1e-12 s at 2 s); outputs of well-conditioned
FMUs then differ by about |dy/dt| 1e-12 s, so 1e-9 of each signal's range
bounds it with a wide margin.

Peers are optional (``pip install -e '.[interop]'`` and Debian ``libtbb12``);
a missing peer skips its tests with the reason.
"""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vrtcosim.interop import peers

pytestmark = pytest.mark.interop

H_EXACT = 2.0 ** -9  # s, exact in binary and in integer ns
T_STOP = 2.0  # s simulated (1024 exact steps)
H_DEFAULT = 1e-3
# connectors of the default system (fmpy's runner records connectors only)
SIGNALS = ["vehicle.position", "thruster.thrust_step_average", "controller.voltage", "ocean.current_velocity"]
EPS = np.finfo(float).eps


def need(peer: str) -> str:
    ok, why = peers.available(peer)
    if not ok:
        print(why)
        pytest.skip(why)
    return why


def assert_same(name: str, got: np.ndarray, ref: np.ndarray, atol: float, what: str):
    err = np.abs(np.asarray(got) - np.asarray(ref))
    i = int(np.argmax(err))
    assert err[i] <= atol, (f"{what}: {name} differs by {err[i]:.3g} (tolerance {atol:.3g}) at sample {i}: "
                            f"{got[i]!r} vs {ref[i]!r}")


def ulp_tol(ref: np.ndarray, n: float = 4.0) -> float:
    return n * EPS * max(float(np.max(np.abs(ref))), 1e-300)


# ---------------------------------------------------------------------- fixtures
def export(fmu_dir: Path, out: Path, *args: str) -> Path:
    """``vrtcosim export-ssp`` in a subprocess, as a user runs it."""
    cmd = [sys.executable, "-c", "import sys; from vrtcosim.cli import main; sys.exit(main())", "export-ssp",
           "--out", str(out), "--fmu-dir", str(fmu_dir), "--algorithm", "jacobi", *args]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, f"export-ssp failed: {p.stderr.strip()[-2000:]}"
    return out


@pytest.fixture(scope="module")
def exact_ssp(built_fmus, fmu_dir, tmp_path_factory) -> Path:
    return export(fmu_dir, tmp_path_factory.mktemp("ssp") / "exact.ssp", "--step", repr(H_EXACT),
                  "--stop", repr(T_STOP))


@pytest.fixture(scope="module")
def default_ssp(built_fmus, fmu_dir, tmp_path_factory) -> Path:
    return export(fmu_dir, tmp_path_factory.mktemp("ssp") / "default.ssp")


@pytest.fixture(scope="module")
def master_exact(exact_ssp):
    """Our master, Jacobi, on the exported SSP (so the bindings it applies are the SSP's)."""
    return peers.run_vrtcosim(exact_ssp, T_STOP, H_EXACT, SIGNALS + ["vehicle.velocity", "thruster.voltage"],
                              algorithm="jacobi")


# ---------------------------------------------------------------------- the SSP itself
def test_exported_ssp_carries_what_the_peers_need(exact_ssp):
    """docs/interop.md, 'What the exported SSP must contain': checked as the peers read it."""
    view = peers.read_ssp(exact_ssp)
    assert view.problems == [], view.problems  # prefixes ssd/ssc/ssv, version 1.0, binding files present
    assert view.osp_step == H_EXACT  # libcosim's step (it crashes without it)
    assert set(view.components) == {"ocean", "thruster", "vehicle", "controller"}
    # every component's first binding carries its values under one set name (ecos applies it by name)
    assert set(view.bindings) == set(view.components)
    assert view.parameter_set_name, view.binding_set_names
    assert view.bindings["vehicle"]["mass"] == pytest.approx(1000.0 * math.pi * 0.15 ** 3, rel=1e-15)
    # every connection end is a declared connector of the right kind; no unconnected input connector (fmpy)
    connected_inputs = set()
    for su, sc, du, dc in view.connections:
        assert view.connectors[su].get(sc) == "output", (su, sc)
        assert view.connectors[du].get(dc) == "input", (du, dc)
        connected_inputs.add((du, dc))
    for comp, conns in view.connectors.items():
        for name, kind in conns.items():
            if kind == "input":
                assert (comp, name) in connected_inputs, f"unconnected input connector {comp}.{name}"
    # valid SSP 1.0: fmpy validates against the standard's XSD
    from fmpy.ssp.ssd import read_ssd

    read_ssd(str(exact_ssp), validate=True)


# ---------------------------------------------------------------------- the system in each peer
def test_libcosim_runs_the_exported_ssp_like_our_jacobi(exact_ssp, master_exact):
    """libcosim, step taken from the SSP's OSP annotation (no step passed), same trajectory to the bit."""
    need("libcosim")
    lc = peers.run_libcosim_ssp(exact_ssp, T_STOP, None, SIGNALS + ["vehicle.velocity", "thruster.voltage"])
    assert lc.h == H_EXACT and lc.steps == 1024
    k = peers.common_steps(lc, master_exact)
    assert len(k) == 1025  # t0 and every step
    for v in SIGNALS + ["vehicle.velocity", "thruster.voltage"]:
        ref = master_exact.at(v, k)
        assert_same(v, lc.at(v, k), ref, ulp_tol(ref), "libcosim vs vrtcosim (Jacobi)")
    assert np.ptp(master_exact.at("vehicle.position", k)) > 1e-4  # the vehicle did move: not a trivial match


def test_ecos_runs_the_exported_ssp_like_our_jacobi(exact_ssp, master_exact):
    """ecos, parameter set named at init.

    ecos re-reads every output after setting the next step's inputs, so a
    direct-feedthrough output it reports (controller.voltage depends on
    position) is the value with the new inputs, and an input it reports is the
    one for the next step.  What ecos transfers is what we transfer: its
    thruster.voltage at t_k is our controller.voltage at t_k.
    """
    need("ecos")
    rec = SIGNALS + ["vehicle.velocity", "thruster.voltage"]
    ec = peers.run_ecos_ssp(exact_ssp, T_STOP, H_EXACT, rec, parameter_set="auto")
    k = peers.common_steps(ec, master_exact)
    assert len(k) == 1025
    for v in ("vehicle.position", "vehicle.velocity", "thruster.thrust_step_average", "ocean.current_velocity"):
        ref = master_exact.at(v, k)
        assert_same(v, ec.at(v, k), ref, ulp_tol(ref), "ecos vs vrtcosim (Jacobi)")
    ref = master_exact.at("controller.voltage", k)
    assert_same("thruster.voltage", ec.at("thruster.voltage", k), ref, ulp_tol(ref),
                "ecos's transferred voltage vs vrtcosim's controller.voltage")


def test_fmpy_ssp_runner_matches_our_jacobi_with_its_first_step(exact_ssp, master_exact):
    """fmpy.ssp: bindings passed by hand (it ignores the SSP's), rows relabelled to the end of their step.

    fmpy starts every connector at 0.0 and never reads initial outputs, so its
    first step runs with all connected inputs 0.  With that first step
    reproduced in our master (manipulators zeroing the connected inputs over
    [0, h]) the trajectories agree to the bit; without it they differ by the
    first step's missing current drag impulse (bounded in the next test).
    """
    need("fmpy-ssp")
    from vrtcosim.engine.execution import Manipulator
    from vrtcosim.ssp import load_ssp

    system = load_ssp(exact_ssp)
    zero_first = [Manipulator(c.dst, lambda t, v: 0.0 if t == 0.0 else v) for c in system.connections]
    like_fmpy = peers.run_vrtcosim(system, T_STOP, H_EXACT, SIGNALS, algorithm="jacobi", manipulators=zero_first)
    fm = peers.run_fmpy_ssp(exact_ssp, T_STOP, H_EXACT, SIGNALS, apply_bindings=True)
    k = peers.common_steps(fm, like_fmpy)
    assert k[0] == 1 and k[-1] == 1024 and len(k) == 1024  # no t0 row; no extra step kept
    for v in SIGNALS:
        ref = like_fmpy.at(v, k)
        assert_same(v, fm.at(v, k), ref, ulp_tol(ref), "fmpy.ssp vs vrtcosim (Jacobi, fmpy's first step)")


def test_fmpy_first_step_effect_is_bounded(exact_ssp, master_exact):
    """fmpy vs the true Jacobi run: its first step lacks the current's drag impulse C_d u_c(0)^2 h, so the
    vehicle lags by dv = C_d u_c(0)^2 h / M; drag and the PD loop only damp that, so |dx(t)| <= dv t."""
    need("fmpy-ssp")
    fm = peers.run_fmpy_ssp(exact_ssp, T_STOP, H_EXACT, SIGNALS, apply_bindings=True)
    k = peers.common_steps(fm, master_exact)
    view = peers.read_ssp(exact_ssp)
    veh = view.bindings["vehicle"]
    C_d = 0.5 * veh["rho"] * veh["aspect_ratio"] * veh["diameter"] ** 2 * veh["drag_coefficient"]
    u0 = float(master_exact.at("ocean.current_velocity", np.array([0]))[0])
    dv = C_d * u0 * u0 * H_EXACT / veh["mass"]
    dx = np.abs(fm.at("vehicle.position", k) - master_exact.at("vehicle.position", k))
    assert np.all(dx <= dv * k * H_EXACT * (1 + 1e-9) + 1e-15), float(np.max(dx / (dv * k * H_EXACT)))
    assert dx[-1] > 0.1 * dv * T_STOP  # and the effect is really there (fmpy's first step differs)


@pytest.mark.parametrize("peer", ["libcosim", "ecos", "fmpy-ssp"])
def test_peers_at_the_default_1ms_step(peer, default_ssp, built_fmus):
    """The exported default SSP (1 ms step) in each peer vs our Jacobi: float-time differences only.

    This needs well-conditioned FMUs: before vrtcosim e320db3 the vehicle's drag step lost every digit at
    the 1e-30 N a thruster at rest gives, and 1-ulp time differences moved the position by up to 1e-4 m.
    """
    need(peer)
    from vrtcosim.engine.execution import Manipulator
    from vrtcosim.ssp import load_ssp

    system = load_ssp(default_ssp)
    manip = []
    if peer == "fmpy-ssp":
        manip = [Manipulator(c.dst, lambda t, v: 0.0 if t == 0.0 else v) for c in system.connections]
    ours = peers.run_vrtcosim(system, T_STOP, H_DEFAULT, SIGNALS, algorithm="jacobi", manipulators=manip)
    if peer == "libcosim":
        tr = peers.run_libcosim_ssp(default_ssp, T_STOP, None, SIGNALS)
    elif peer == "ecos":
        tr = peers.run_ecos_ssp(default_ssp, T_STOP, H_DEFAULT, SIGNALS)
    else:
        tr = peers.run_fmpy_ssp(default_ssp, T_STOP, H_DEFAULT, SIGNALS)
    k = peers.common_steps(tr, ours)
    assert len(k) >= 2000
    for v in ("vehicle.position", "thruster.thrust_step_average", "ocean.current_velocity"):
        ref = ours.at(v, k)
        assert_same(v, tr.at(v, k), ref, 1e-9 * np.ptp(ref) + ulp_tol(ref), f"{peer} vs vrtcosim at 1 ms")


# ---------------------------------------------------------------------- parameter bindings
@pytest.fixture(scope="module")
def offset_ssp(built_fmus, fmu_dir, tmp_path_factory) -> Path:
    """The default system with the vehicle starting 2 cm off station (design quantity x0)."""
    return export(fmu_dir, tmp_path_factory.mktemp("ssp") / "offset.ssp", "--set", "x0=0.02", "--step",
                  repr(H_EXACT), "--stop", "0.5")


def test_libcosim_applies_the_bindings(offset_ssp):
    need("libcosim")
    lc = peers.run_libcosim_ssp(offset_ssp, 20 * H_EXACT, None, ["vehicle.position"])
    assert lc.values["vehicle.position"][0] == 0.02


def test_ecos_applies_the_parameter_set_only_when_named(offset_ssp):
    need("ecos")
    named = peers.run_ecos_ssp(offset_ssp, 20 * H_EXACT, H_EXACT, ["vehicle.position"], parameter_set="auto")
    unnamed = peers.run_ecos_ssp(offset_ssp, 20 * H_EXACT, H_EXACT, ["vehicle.position"], parameter_set=None)
    assert named.values["vehicle.position"][0] == 0.02
    assert unnamed.values["vehicle.position"][0] == 0.0  # the FMU's start value: the set was not applied


def test_fmpy_ssp_runner_ignores_the_bindings(offset_ssp):
    need("fmpy-ssp")
    # the first steps suffice: the vehicle starts where its x0 says
    ignored = peers.run_fmpy_ssp(offset_ssp, 3 * H_EXACT, H_EXACT, ["vehicle.position"], apply_bindings=False)
    passed = peers.run_fmpy_ssp(offset_ssp, 3 * H_EXACT, H_EXACT, ["vehicle.position"], apply_bindings=True)
    # after one step the vehicle is within v h of where it started
    assert abs(ignored.values["vehicle.position"][0]) < 1e-3
    assert abs(passed.values["vehicle.position"][0] - 0.02) < 1e-3


# ---------------------------------------------------------------------- each FMU alone
def _alone_cases():
    # (unit, start values, outputs): inputs held at a value that exercises the unit
    return [
        ("vehicle", {"thrust": 0.8, "current_velocity": 0.1}, ["position", "velocity", "drag_force"]),
        ("thruster", {"voltage": 3.0}, ["thrust", "mean_thrust", "thrust_step_average", "frequency"]),
        ("controller", {"position": 0.01, "thrust": 0.2}, ["voltage", "current_estimate", "position_error"]),
        ("ocean", {}, ["current_velocity", "current_acceleration"]),
    ]


@pytest.mark.parametrize("unit,start,outputs", _alone_cases(), ids=[c[0] for c in _alone_cases()])
def test_each_fmu_alone_in_libcosim_ecos_and_fmpy(unit, start, outputs, built_fmus):
    """One FMU, inputs held, 0.5 s at the exact step: libcosim, ecos and fmpy.simulate_fmu vs our master."""
    from vrtcosim.engine.execution import simulate
    from vrtcosim.system import System

    fmu = built_fmus[unit]
    stop = 256 * H_EXACT
    rec = [f"{unit}.{o}" for o in outputs]
    sysm = System(name=f"{unit}_alone")
    sysm.add_unit(unit, fmu=str(fmu), parameters=dict(start))
    res = simulate(sysm, stop=stop, step=H_EXACT, algorithm="jacobi", record=rec, interval=H_EXACT,
                   handle_sigint=False)
    k_ref = np.rint(res["time"] / H_EXACT).astype(np.int64)
    ours = peers.Trajectory("vrtcosim", H_EXACT, 0.0, k_ref, {v: np.asarray(res[v]) for v in rec})
    ran = []
    for peer in ("libcosim", "ecos"):
        ok, why = peers.available(peer)
        if not ok:
            print(why)
            continue
        if peer == "libcosim":
            tr = peers.run_libcosim_fmus({unit: fmu}, stop, H_EXACT, rec, start_values={unit: start})
        else:
            tr = peers.run_ecos_fmus({unit: fmu}, stop, H_EXACT, rec, start_values={unit: start})
        k = peers.common_steps(tr, ours)
        assert len(k) == 257
        for v in rec:
            ref = ours.at(v, k)
            assert_same(v, tr.at(v, k), ref, ulp_tol(ref), f"{peer} vs vrtcosim, {unit} alone")
        ran.append(peer)
    from fmpy import simulate_fmu

    fm = simulate_fmu(str(fmu), stop_time=stop, step_size=H_EXACT, output_interval=H_EXACT, start_values=start,
                      output=outputs, fmi_type="CoSimulation")
    kf = np.rint(fm["time"] / H_EXACT).astype(np.int64)
    ftr = peers.Trajectory("fmpy", H_EXACT, 0.0, kf, {f"{unit}.{o}": np.asarray(fm[o]) for o in outputs})
    k = peers.common_steps(ftr, ours)
    for v in rec:
        ref = ours.at(v, k)
        assert_same(v, ftr.at(v, k), ref, ulp_tol(ref), f"fmpy.simulate_fmu vs vrtcosim, {unit} alone")
    assert np.ptp(ours.values[rec[0]]) > 0 or unit == "controller"  # the unit did something
    if not ran:
        pytest.skip("libcosim and ecos unavailable; only fmpy compared")


# ---------------------------------------------------------------------- a non-Python host: the ecos CLI
def test_ecos_command_line_runs_the_fmus_with_or_without_libpython_preloaded(exact_ssp, master_exact, built_fmus, tmp_path):
    """A C++ host (ecos's CLI) runs the pythonfmu FMUs given LD_PRELOAD=libpython and PYTHONPATH (numpy), or PYTHONPATH alone.

    Its CSV prints values with 6 decimals ('%f'), so the comparison tolerance
    is half a unit of the 6th decimal.
    """
    need("ecos-cli")
    try:
        env = peers.c_host_env()
    except peers.PeerError as e:
        pytest.skip(str(e))
    # the whole exported system, parameter set named: 0.5 s = 256 steps (the CLI needs >= 10)
    work = tmp_path / "ssp"
    work.mkdir()
    proc, csv = peers.run_ecos_cli(exact_ssp, 256 * H_EXACT, H_EXACT, work, parameter_set=peers.read_ssp(exact_ssp).parameter_set_name, env=env)
    assert proc.returncode == 0, f"ecos CLI failed ({proc.returncode}): {proc.stderr[-1500:]}"
    assert csv is not None, "ecos CLI wrote no CSV"
    data = peers.read_ecos_csv(csv)
    k = np.rint(data["time"] / H_EXACT).astype(np.int64)
    assert k[0] == 0 and k[-1] == 256
    for v in ("vehicle.position", "ocean.current_velocity", "thruster.thrust_step_average"):
        assert_same(v, data[v], master_exact.at(v, k), 0.5e-6 + 1e-12, "ecos CLI (CSV, 6 decimals) vs vrtcosim")
    assert np.ptp(data["ocean.current_velocity"]) > 1e-3
    # the numpy-using FMU alone (the ocean), with the preload and, since the binary names libpython
    # as DT_AUXILIARY, without it (tests/test_c_hosts.py: with no environment at all)
    for fmu in (built_fmus["ocean"],):
        d = tmp_path / fmu.stem
        d.mkdir()
        proc, csv = peers.run_ecos_cli(fmu, 0.1, 0.01, d, env=env)
        assert proc.returncode == 0 and csv is not None, proc.stderr[-1500:]
        bare = {k_: v_ for k_, v_ in env.items() if k_ != "LD_PRELOAD"}
        d2 = tmp_path / (fmu.stem + "_bare")
        d2.mkdir()
        proc2, csv2 = peers.run_ecos_cli(fmu, 0.1, 0.01, d2, env=bare)
        assert proc2.returncode == 0 and csv2 is not None, f"without LD_PRELOAD: {proc2.returncode} {proc2.stderr[-1500:]}"
        assert np.array_equal(np.loadtxt(csv, delimiter=",", skiprows=1), np.loadtxt(csv2, delimiter=",", skiprows=1))
