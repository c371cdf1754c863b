"""``python -m maglev``: the same command line as the ``maglev`` console script."""
import sys

from .cli import main

sys.exit(main())
