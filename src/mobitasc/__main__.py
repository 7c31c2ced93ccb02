"""``python -m mobitasc``: the ``mobitasc`` command."""

import sys

from mobitasc.cli import main

sys.exit(main())
