"""`python -m tuning.identify LOG.csv ... --out PARAMS.json`: the command line lives in
`jaxemu.cli.identify` (identification is analysis, not tuning; this name is kept for the
documented command)."""
import sys

from jaxemu.cli.identify import main

if __name__ == "__main__":
    sys.exit(main())
