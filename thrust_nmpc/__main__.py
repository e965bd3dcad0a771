"""``python -m thrust_nmpc``: the ``thrust-nmpc`` command."""
import sys

from .cli import main

sys.exit(main())
