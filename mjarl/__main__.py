"""`python -m mjarl` is the `mjarl` command."""

import sys

from mjarl.cli import main

sys.exit(main())
