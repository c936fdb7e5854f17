"""``python -m dexdribbler``: the same as the ``dexdribbler`` command."""

import sys

from dexdribbler.cli import main

sys.exit(main())
