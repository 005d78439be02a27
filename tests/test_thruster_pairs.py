"""Several thruster pairs on one vehicle, from one design: bindings keyed by model, summed thrust."""
import json
import subprocess
import sys

import numpy as np
import pytest

from vrtcosim.design import Design, apply_values, check_system, default_system, thruster_units
from vrtcosim.engine.execution import simulate
from vrtcosim.system import System, SystemError_


@pytest.mark.parametrize("n", [2, 3])
def test_every_pair_follows_one_design_change(built_fmus, fmu_dir, n):
    s = default_system(fmu_dir, thruster_pairs=n, stop=0.1)
    pairs = thruster_units(s)
    assert pairs == ["thruster"] + [f"thruster{k}" for k in range(2, n + 1)]
    apply_values(s, {"K_MC": 5.0})
    assert [s.units[p].parameters["K_MC"] for p in pairs] == [5.0] * n
    assert s.units["controller"].parameters["K_MC"] == 5.0
    assert s.units["controller"].parameters["thruster_pairs"] == n
    # a pair's own name sets the design quantity: every pair (and the controller) follows
    apply_values(s, {f"thruster{n}.K_MC": 4.5})
    assert [s.units[p].parameters["K_MC"] for p in pairs] == [4.5] * n
    sums = {c.dst for c in s.connections if c.combine == "sum"}
    assert sums == {"vehicle.thrust", "controller.thrust"}
    assert sorted(c.dst for c in s.connections if c.src == "controller.voltage") == sorted(f"{p}.voltage" for p in pairs)
    notes = [w for w in check_system(s) if w.topic == "thruster"]
    assert any("identical pairs" in w.message for w in notes)


def test_vehicle_thrust_is_the_sum_of_the_pairs(built_fmus, fmu_dir):
    s = default_system(fmu_dir, thruster_pairs=2, stop=0.5)
    rec = ["thruster.thrust_step_average", "thruster2.thrust_step_average", "vehicle.thrust", "controller.thrust"]
    r = simulate(s, record=rec, interval=1e-3)
    total = r["thruster.thrust_step_average"] + r["thruster2.thrust_step_average"]
    assert np.max(np.abs(total)) > 1e-3  # the loop does something
    np.testing.assert_array_equal(r["vehicle.thrust"], total)
    np.testing.assert_array_equal(r["controller.thrust"], total)


@pytest.mark.parametrize("law", [0, 1])
def test_two_pairs_equal_one_pair_with_twice_the_steady_map(built_fmus, fmu_dir, law):
    """Thrust is proportional to C_v for a given voltage history (eq. 1-5), and C_v ~ D^4 at fixed L/D:
    two identical pairs = one pair with nozzle 2^(1/4) D, for the PD law and the observer law alike."""
    base = Design(law=law, wind_speed=6.0)
    two = simulate(default_system(fmu_dir, base, thruster_pairs=2, stop=3.0), record=["vehicle.position",
                                                                                     "controller.voltage"])
    one = simulate(default_system(fmu_dir, base.update({"nozzle_diameter": base.nozzle_diameter * 2 ** 0.25}),
                                  stop=3.0), record=["vehicle.position", "controller.voltage"])
    x2, x1 = two["vehicle.position"], one["vehicle.position"]
    assert np.max(np.abs(x1)) > 1e-4
    np.testing.assert_allclose(x2, x1, rtol=0, atol=1e-9 * np.max(np.abs(x1)) + 1e-15)
    np.testing.assert_allclose(two["controller.voltage"], one["controller.voltage"], rtol=0, atol=1e-8)


def test_pairs_are_structural_and_bounded(built_fmus, fmu_dir):
    s = default_system(fmu_dir, thruster_pairs=2)
    with pytest.raises(ValueError, match="thruster_pairs.*fixed when the system is built"):
        apply_values(s, {"thruster_pairs": 3})
    with pytest.raises(ValueError, match="'thruster_pairs' = 0"):
        Design(thruster_pairs=0)
    s.units["thruster2"].parameters["eta"] = 3.0  # a deliberate mismatch
    assert any("differs from 'thruster' in eta" in w.message for w in check_system(s))


def test_summing_connections_need_to_be_declared():
    s = System("t")
    for n in ("a", "b", "c"):
        s.add_unit(n, fmu=f"{n}.fmu")
    s.connect("a.y", "c.u")
    with pytest.raises(SystemError_, match="already connected.*combine='sum'"):
        s.connect("b.y", "c.u")
    s2 = System("t2")
    for n in ("a", "b", "c"):
        s2.add_unit(n, fmu=f"{n}.fmu")
    s2.connect_sum(["a.y", "b.y"], "c.u")
    assert [c.combine for c in s2.connections] == ["sum", "sum"]
    with pytest.raises(SystemError_, match="unknown combine"):
        s2.connect("a.y", "c.v", combine="mean")


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-c", "import sys; from vrtcosim.cli import main; sys.exit(main())", *args],
                          cwd=cwd, capture_output=True, text=True, timeout=300)


def test_cli_thruster_pairs_and_a_pair_by_name(built_fmus, fmu_dir, tmp_path):
    r = _cli("run", "--fmu-dir", str(fmu_dir), "--thruster-pairs", "2", "--set", "thruster2.K_MC=5", "--stop", "0.2",
             "--out", "r.csv", "--record", "thruster.thrust_step_average,thruster2.thrust_step_average,vehicle.thrust",
             cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    head = (tmp_path / "r.csv").read_text().splitlines()[0]
    assert "thruster2.thrust_step_average" in head
    side = json.loads((tmp_path / "r.csv.json").read_text())
    params = json.dumps(side)
    assert "thruster2" in params
    bad = _cli("run", "--fmu-dir", str(fmu_dir), "--thruster-pairs", "2", "--set", "thruster3.K_MC=5", "--stop", "0.1",
               "--out", "b.csv", cwd=tmp_path)
    assert bad.returncode != 0 and "unknown unit 'thruster3'" in bad.stderr and "did you mean" in bad.stderr
    zero = _cli("run", "--fmu-dir", str(fmu_dir), "--thruster-pairs", "0", cwd=tmp_path)
    assert zero.returncode == 2 and "--thruster-pairs" in zero.stderr


def test_ssp_export_refuses_a_summing_connection(built_fmus, fmu_dir, tmp_path):
    from vrtcosim.ssp import SspError, export_ssp

    with pytest.raises(SspError, match="'controller.thrust' sums several connections; SSP 1.0 has no connection functions"):
        export_ssp(default_system(fmu_dir, thruster_pairs=2), tmp_path / "two.ssp")
    assert not (tmp_path / "two.ssp").exists()
