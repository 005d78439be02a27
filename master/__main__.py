"""``python -m vrtcosim`` is the ``vrtcosim`` console script."""
import sys

from vrtcosim.cli import main

sys.exit(main())
