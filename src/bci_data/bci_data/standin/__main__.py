"""``python -m bci_data.standin``: see :mod:`bci_data.standin.cli`."""
import sys

from .cli import main

sys.exit(main())
