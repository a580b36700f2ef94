"""`python -m sitl`: see sitl/cli.py."""

import sys

from sitl.cli import main

sys.exit(main())
