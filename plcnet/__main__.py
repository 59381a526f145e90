"""`python -m plcnet` is the same as the `plcnet` command."""

import sys

from plcnet.cli import main

sys.exit(main())
