"""``python -m quacamfm``: the ``quacamfm`` command (:mod:`quacamfm.cli.main`)."""

import sys

from quacamfm.cli.main import main

if __name__ == "__main__":
    sys.exit(main())
