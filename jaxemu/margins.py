"""`python -m jaxemu.margins`: the command line lives in `jaxemu.cli.margins`."""
import sys

from .cli.margins import main

if __name__ == "__main__":
    sys.exit(main())
