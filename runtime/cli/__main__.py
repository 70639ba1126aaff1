"""`python -m runtime.cli`: the `vista-edge` command."""

import sys

from runtime.cli import main

sys.exit(main())
