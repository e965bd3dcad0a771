"""``python -m thrust_nmpc.scenarios``: the ``thrust-nmpc run`` command under its first name
(:mod:`thrust_nmpc.cli.run`)."""

import sys

from .cli.run import main

if __name__ == "__main__":
    sys.exit(main())
