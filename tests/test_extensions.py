"""The extension claims of docs/architecture.md that no other test holds: a unit kind and a
subcommand, each registered from this test module the way the document says."""
from __future__ import annotations

import argparse

import numpy as np

from vrtcosim.cli import COMMANDS, command, main
from vrtcosim.design import default_system
from vrtcosim.engine.execution import simulate
from vrtcosim.units.python import PhysicsUnit
from vrtcosim.units.registry import UNIT_KINDS, register_kind


def test_a_unit_kind_registered_from_a_test_runs(fmu_dir, built_fmus):
    made = []

    @register_kind("toy-physics")
    def _toy(decl, fmu_dir, isolate, timeout):
        made.append(decl.name)
        return PhysicsUnit(decl.name, unit=decl.model)

    try:
        system = default_system(fmu_dir, stop=0.05)
        reference = simulate(system.copy(), record=["vehicle.position"])
        system.replace_unit("vehicle", kind="toy-physics", model="vehicle")
        toy = simulate(system, record=["vehicle.position"])
    finally:
        del UNIT_KINDS["toy-physics"]
    assert made == ["vehicle"]
    # the physics unit runs the FMU's own model runner: the same numbers
    assert np.array_equal(toy["vehicle.position"], reference["vehicle.position"])
    assert np.any(reference["vehicle.position"] != 0.0)


def test_a_subcommand_registered_from_a_test_runs(capsys):
    @command("toy-echo", "print its argument (a test's subcommand)")
    def _setup(p: argparse.ArgumentParser):
        p.add_argument("word")

        def run(args) -> int:
            print(f"echo {args.word}")
            return 0

        return run

    try:
        assert main(["toy-echo", "hello"]) == 0
        assert capsys.readouterr().out == "echo hello\n"
    finally:
        del COMMANDS["toy-echo"]
