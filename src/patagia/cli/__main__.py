"""`python -m patagia.cli`: the `patagia` command."""

import sys

from .main import main

sys.exit(main())
