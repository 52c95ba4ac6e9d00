"""`python -m jaxemu.launch`: the command line lives in `jaxemu.cli.launch`."""
import sys

from .cli.launch import main

if __name__ == "__main__":
    sys.exit(main())
