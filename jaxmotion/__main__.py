"""``python -m jaxmotion`` is the ``jaxmotion`` command (see ``jaxmotion --help``)."""

import sys

from ._cli import main

if __name__ == "__main__":
    sys.exit(main())
