"""``vrtcosim diagram``: the drawn graph's nodes and edges (not pixels) for the default system,
``--thruster-pairs 3`` and an imported SSP with a unit swapped for hardware."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from vrtcosim.design import configure
from vrtcosim.diagram import DiagramError, build_diagram, draw

DEFAULT_EDGES = {
    (("ocean", "current_velocity"), ("vehicle", "current_velocity")),
    (("controller", "voltage"), ("thruster", "voltage")),
    (("thruster", "thrust_step_average"), ("vehicle", "thrust")),
    (("thruster", "thrust_step_average"), ("controller", "thrust")),
    (("vehicle", "position"), ("controller", "position")),
}


def cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-c", "import sys; from vrtcosim.cli import main; sys.exit(main())",
                           "diagram", *args], capture_output=True, text=True, timeout=300, cwd=cwd)


def check_drawn(d, path):
    drawn = draw(d, path)
    assert drawn["blocks"] == list(d.blocks) and drawn["sums"] == list(d.sums)
    assert drawn["edges"] == [(e.src, e.dst) for e in d.edges]
    data = Path(path).read_bytes()
    assert data.startswith(b"\x89PNG") if path.suffix == ".png" else b"<svg" in data
    return drawn


def test_default_system(tmp_path):
    d = build_diagram(configure({}, fmu_dir=str(tmp_path)))
    assert set(d.blocks) == {"ocean", "thruster", "vehicle", "controller"} and d.sums == {}
    assert {(e.src, e.dst) for e in d.edges} == DEFAULT_EDGES and len(d.edges) == 5
    # Gauss-Seidel order numbered: the stepping sequence of the engine
    assert d.algorithm == "gauss-seidel" and d.order == ["ocean", "thruster", "vehicle", "controller"]
    assert [d.blocks[u].order for u in d.order] == [1, 2, 3, 4]
    assert "position_setpoint" in d.blocks["controller"].inputs and "drag_force" in d.blocks["vehicle"].outputs
    assert not any(b.swapped for b in d.blocks.values())
    check_drawn(d, tmp_path / "default.png")
    # Jacobi: one phase, every unit 1
    dj = build_diagram(configure({}, fmu_dir=str(tmp_path)), "jacobi")
    assert {b.order for b in dj.blocks.values()} == {1}


def test_three_thruster_pairs_meet_in_sum_nodes(tmp_path):
    d = build_diagram(configure({"thruster_pairs": 3}, fmu_dir=str(tmp_path)))
    thrusters = ["thruster", "thruster2", "thruster3"]
    assert set(d.blocks) == {"ocean", "vehicle", "controller", *thrusters}
    assert set(d.sums) == {"sum:vehicle.thrust", "sum:controller.thrust"}
    edges = {(e.src, e.dst) for e in d.edges}
    for s, dst in (("sum:vehicle.thrust", ("vehicle", "thrust")), ("sum:controller.thrust", ("controller", "thrust"))):
        assert ((s, ""), dst) in edges
        assert {e.src for e in d.edges if e.dst == (s, "")} == {(t, "thrust_step_average") for t in thrusters}
    assert {e.dst for e in d.edges if e.src == ("controller", "voltage")} == {(t, "voltage") for t in thrusters}
    assert len(d.edges) == 1 + 3 + 2 * (3 + 1) + 1
    assert d.order == ["ocean", *thrusters, "vehicle", "controller"]
    check_drawn(d, tmp_path / "pairs3.svg")
    p = cli("--thruster-pairs", "3", "--out", str(tmp_path / "cli.png"))
    assert p.returncode == 0, p.stderr
    assert "6 units, 2 sum nodes, 13 arrows" in p.stderr and (tmp_path / "cli.png").stat().st_size > 10_000


def test_an_imported_ssp_with_a_swapped_unit(built_fmus, fmu_dir, tmp_path):
    from vrtcosim.hil.unit import swap
    from vrtcosim.ssp import load_ssp

    ssp = tmp_path / "default.ssp"
    p = subprocess.run([sys.executable, "-c", "import sys; from vrtcosim.cli import main; sys.exit(main())",
                        "export-ssp", "--out", str(ssp), "--fmu-dir", str(fmu_dir)], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    system = load_ssp(ssp)
    url = "udp://127.0.0.1:5555"
    swap(system, "thruster", url)
    d = build_diagram(system)
    assert set(d.blocks) == {"ocean", "thruster", "vehicle", "controller"}
    assert {(e.src, e.dst) for e in d.edges} == DEFAULT_EDGES
    t = d.blocks["thruster"]
    assert t.swapped and t.kind == "hardware" and t.source == url and t.model == "thruster"
    assert [u for u, b in d.blocks.items() if b.swapped] == ["thruster"]
    check_drawn(d, tmp_path / "swapped.svg")
    p = cli(str(ssp), "--swap", f"thruster={url}", "--out", str(tmp_path / "cli.svg"))
    assert p.returncode == 0, p.stderr
    assert "swapped for hardware: thruster" in p.stderr


@pytest.mark.parametrize("args,message", [
    (["--out", "x.txt"], "give a .png or .svg file name"),
    (["missing.ssp", "--out", "x.png"], "system file 'missing.ssp' not found"),
    (["--out", "nofolder/x.png"], "folder 'nofolder' does not exist"),
    (["--swap", "rudder=udp://127.0.0.1:5555", "--out", "x.png"], "unknown unit 'rudder'"),
])
def test_bad_input_is_one_line(args, message, tmp_path):
    p = cli(*args, cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vrtcosim diagram: error: ") and message in lines[0], p.stderr
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_an_unknown_algorithm_is_refused(tmp_path):
    with pytest.raises(DiagramError, match="unknown algorithm 'newton'"):
        build_diagram(configure({}, fmu_dir=str(tmp_path)), "newton")


def test_reproduce_draws_the_default_system(tmp_path):
    """What ``vrtcosim reproduce`` adds (system_diagram.png), without the rest of the reproduction."""
    from vrtcosim.experiments.system_diagram import write_default_diagram

    rec = write_default_diagram(tmp_path, tmp_path / "fmus")
    assert rec["units"] == ["ocean", "thruster", "vehicle", "controller"] and rec["arrows"] == 5
    assert all(f"Fig. {n}" in rec["caption"] for n in (10, 13, 15))
    assert Path(rec["file"]).read_bytes().startswith(b"\x89PNG")
