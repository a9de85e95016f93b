"""`python -m gcs`: the same command line as the `gcs` console script."""

from gcs.cli import entry

if __name__ == "__main__":  # pragma: no cover
    entry()
