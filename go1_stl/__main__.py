"""`python -m go1_stl` = the `go1-stl` command."""

import sys

from go1_stl.cli import main

sys.exit(main())
