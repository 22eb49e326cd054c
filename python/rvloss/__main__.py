"""``python -m rvloss cluster|refine|eval DATA_DIR ...``: see :mod:`rvloss.datasets`."""

import sys

from .datasets.cli import main

if __name__ == "__main__":
    sys.exit(main())
