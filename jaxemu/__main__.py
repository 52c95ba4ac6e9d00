"""`python -m jaxemu reproduce ...`: the command line lives in `jaxemu.cli.reproduce`."""
import sys

from .cli.reproduce import main

if __name__ == "__main__":
    sys.exit(main())
