"""`python -m hil COMMAND …`: the same as `pmsm-bench COMMAND …`."""

import sys

from hil.commands.main import main

if __name__ == "__main__":  # spawned worker processes (Dask) import this module too
    sys.exit(main())
