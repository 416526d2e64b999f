"""`python -m plant_emulator [options]`: the same command as `pmsm-bench plant [options]`."""

import sys

from hil.cli import main

if __name__ == "__main__":
    sys.exit(main(["plant", *sys.argv[1:]]))
