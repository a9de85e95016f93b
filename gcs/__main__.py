"""`python -m gcs`: the same command line as the `gcs` console script."""

import sys

from gcs.cli import main

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
