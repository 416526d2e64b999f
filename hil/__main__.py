"""`python -m hil COMMAND …`: the same as `pmsm-bench COMMAND …`."""

import sys

from hil.commands.main import main

sys.exit(main())
