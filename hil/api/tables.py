"""Arrow tables as pandas DataFrames: pandas is the optional extra `pmsm-bench[pandas]`."""

from __future__ import annotations

import importlib.util

from hil.errors import BenchError

PANDAS_INSTALL = "pip install 'pmsm-bench[pandas]'"


def to_pandas(table):
    """`table` (a pyarrow.Table) as a pandas.DataFrame; BenchError naming the extra to install when pandas is missing."""
    if importlib.util.find_spec("pandas") is None:
        raise BenchError(f"pandas is not installed: the DataFrame views need it ({PANDAS_INSTALL}); "
                         "the Arrow tables (.trace, .table) work without it")
    return table.to_pandas()
