"""``python -m calibra_engine.cli``: the same as the ``calibra`` command."""

import sys

from calibra_engine.cli import main

sys.exit(main())
