"""`python -m jaxemu.montecarlo ...` (see `jaxemu.montecarlo.cli`)."""
import sys

from .cli import main

sys.exit(main())
