"""``python -m auvmj``: the same as the ``auvmj`` command."""

import sys

try:
    from auvmj.cli import main
except KeyboardInterrupt:  # Ctrl-C while the interpreter imports the CLI: no traceback
    sys.exit(130)

sys.exit(main())
