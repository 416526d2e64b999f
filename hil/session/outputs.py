"""Where a run's files go: one folder per run, claimed atomically, never shared, and its report.json.

`run_dir(out, scenario, label)` is a context manager: it claims the folder (``--out DIR``, else
``runs/<scenario>-<label>-<YYYYmmdd-HHMMSS>`` with ``-2``, ``-3``, … appended when that name is
taken — `mkdir` is the atomic claim, so two runs started in the same second never share a folder)
and removes it again if the run fails before writing anything into it (a bus that cannot be
opened, bad input found late), so failed starts leave no empty folders behind (nor an empty `runs/`
that the claim created).  A run that wrote its report also gets RUN_SCENARIO, the text of the scenario file
as it was read when the run started, so `replay` works on the folder from anywhere, after the file changed
or on another machine.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from hil.errors import ConfigError
from hil.results.report import to_json

RUNS = Path("runs")
#: the scenario file's text as the run read it, kept beside report.json
RUN_SCENARIO = "scenario.toml"


def claim_run_dir(out: str | Path | None, scenario, label: str) -> Path:
    """Create the run's folder and return it; an explicit `out` may already exist (the user chose it), but not
    hold a run: a second run into it would overwrite the first one's report.json."""
    if out is not None:
        path = Path(out)
        if (path / "report.json").exists():
            raise ConfigError("--out", f"{path} holds a run already (report.json)",
                              "choose another folder, or remove that one first")
        _mkdir(path, exist_ok=True, key="--out")
        return path
    base = RUNS / f"{Path(scenario.path).stem}-{label}-{time.strftime('%Y%m%d-%H%M%S')}"
    for n in range(1, 10_000):
        path = base if n == 1 else base.with_name(f"{base.name}-{n}")
        if _mkdir(path, exist_ok=False, key="runs/"):
            return path
    raise ConfigError("runs/", f"{base}: 9999 runs started in one second", "pass --out DIR")


def _mkdir(path: Path, *, exist_ok: bool, key: str) -> bool:
    """mkdir -p; False when `path` exists and `exist_ok` is False; ConfigError naming `key` when it cannot be made."""
    try:
        path.mkdir(parents=True, exist_ok=exist_ok)
    except FileExistsError:
        if exist_ok:
            raise ConfigError(key, f"{path} exists and is not a directory", "choose another --out") from None
        return False
    except OSError as exc:
        raise ConfigError(key, f"cannot create {path}: {exc.strerror or exc}", "choose a writable --out DIR") from None
    return True


@contextmanager
def run_dir(out: str | Path | None, scenario, label: str) -> Iterator[Path]:
    """The claimed run folder; removed again (when still empty) if the body raises.  Once the body has
    written report.json, RUN_SCENARIO holds the scenario's text as read at the claim."""
    runs_existed = RUNS.is_dir()
    text = _scenario_text(scenario)
    path = claim_run_dir(out, scenario, label)
    try:
        yield path
    except BaseException:
        for folder in (path, RUNS) if out is None and not runs_existed else (path,):
            try:
                folder.rmdir()
            except OSError:
                pass  # not empty: what the run wrote stays
        raise
    finally:
        if text is not None and (path / "report.json").is_file():
            (path / RUN_SCENARIO).write_text(text)


def _scenario_text(scenario) -> str | None:
    """The text of the file the scenario was read from (None for one built in memory)."""
    try:
        return Path(scenario.path).read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError):
        return None


def write_report(out_dir: Path, report: dict) -> Path:
    """Write `report` as out_dir/report.json (one JSON object and a newline); returns the path."""
    path = out_dir / "report.json"
    path.write_text(to_json(report) + "\n")
    return path
