"""``python -m maglev``: the same command line as the ``maglev`` console script."""
import sys

from .cli import main

if __name__ == "__main__":   # importing maglev.__main__ (pydoc, a module walk) must not run the CLI
    sys.exit(main())
