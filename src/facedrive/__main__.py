"""``python -m facedrive``: the ``facedrive`` command, for environments without its script on PATH."""

import sys

from .cli import main

sys.exit(main())
