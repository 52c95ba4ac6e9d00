"""`python -m jaxemu.montecarlo ...` (see `jaxemu.cli.montecarlo`)."""
import sys

from ..cli.montecarlo import main

sys.exit(main())
