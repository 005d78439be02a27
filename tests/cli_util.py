"""Running the console script in the test's process."""
from __future__ import annotations

from vrtcosim.cli import main


def rc_of(capsys, *argv):
    """(exit code, stderr) of ``vrtcosim ARGV...`` run in this process (argparse's exits included)."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as e:  # argparse
        rc = e.code
    return rc, capsys.readouterr().err
