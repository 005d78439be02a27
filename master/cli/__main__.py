"""``python -m vrtcosim.cli`` is the ``vrtcosim`` console script."""
import sys

from vrtcosim.cli import main

sys.exit(main())
