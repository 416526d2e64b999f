"""`python -m plant_emulator [options]`: an entry point, like a console_scripts line, for `pmsm-bench plant`.

Nothing imports this module; it hands the command line to the top package by name (runpy), so the
library below stays free of upward imports.
"""

import runpy
import sys

sys.argv[1:1] = ["plant"]
runpy.run_module("hil", run_name="__main__", alter_sys=True)
