"""Where a run's files go: one folder per run, claimed atomically, never shared, and its report.json.

`run_dir(out, scenario, label)` is a context manager: it claims the folder (``--out DIR``, else
``runs/<scenario>-<label>-<YYYYmmdd-HHMMSS>`` with ``-2``, ``-3``, … appended when that name is
taken — `mkdir` is the atomic claim, so two runs started in the same second never share a folder)
and removes it again if the run fails before writing anything into it (a bus that cannot be
opened, bad input found late), so failed starts leave no empty folders behind (nor an empty `runs/`
that the claim created).  A run that wrote its report also gets RUN_SCENARIO, the text of the scenario file
as it was read when the run started, so `replay` works on the folder from anywhere, after the file changed
or on another machine. `--out` never follows a symbolic link: a link as the folder, or as report.json inside
it, is refused (exit 2); nor does it take a folder that holds a run already.

`write_report` survives a full disk or an unwritable folder: the report then goes to
FALLBACK_DIR (the system's temporary folder unless PMSM_BENCH_FALLBACK_DIR names another), the
storage error is printed on stderr with both paths and kept in `STORAGE_ERRORS`, and the command
still exits with the run's verdict.
"""

from __future__ import annotations

import os
import re
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from hil.errors import ConfigError
from hil.results.report import to_json

RUNS = Path("runs")
#: the scenario file's text as the run read it, kept beside report.json
RUN_SCENARIO = "scenario.toml"
#: storage errors met by write_report in this process (the command's last lines name them)
STORAGE_ERRORS: list[str] = []


def fallback_dir() -> Path:
    """Where a report goes when its run folder cannot take it."""
    return Path(os.environ.get("PMSM_BENCH_FALLBACK_DIR") or tempfile.gettempdir()) / "pmsm-bench-reports"


def claim_run_dir(out: str | Path | None, scenario, label: str) -> Path:
    """Create the run's folder and return it; an explicit `out` may already exist (the user chose it), but not
    hold a run: a second run into it would overwrite the first one's report.json."""
    if out is not None:
        path = Path(out)
        if path.is_symlink():
            raise ConfigError("--out", f"{path} is a symbolic link (to {os.readlink(path)}); a run never writes "
                                       "through one", "give the real folder")
        if (path / "report.json").exists() and not (path / "report.json").is_symlink():
            raise ConfigError("--out", f"{path} holds a run already (report.json)",
                              "choose another folder, or remove that one first")
        _mkdir(path, exist_ok=True, key="--out")
        for name in ("report.json",):
            if (path / name).is_symlink():
                raise ConfigError("--out", f"{path / name} is a symbolic link; a run never writes through one",
                                  "remove it or choose another --out")
        return path
    label = re.sub(r"[^A-Za-z0-9._-]+", "-", label)  # a plug-in named package.module:Class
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
            try:
                _write_new(path / RUN_SCENARIO, text.encode())
            except OSError as exc:  # a full disk: the report is kept, the copy of the scenario is not
                message = f"storage error: cannot write {path / RUN_SCENARIO}: {exc.strerror or exc}"
                STORAGE_ERRORS.append(message)
                print(f"pmsm-bench: {message}", file=sys.stderr)


def _scenario_text(scenario) -> str | None:
    """The text of the file the scenario was read from (None for one built in memory)."""
    try:
        return Path(scenario.path).read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError):
        return None


def write_report(out_dir: Path, report: dict) -> Path:
    """Write `report` as out_dir/report.json (one JSON object and a newline, never through a symbolic
    link); returns the path. When the folder cannot take it (full disk, read-only, permissions) the
    report goes to fallback_dir() instead and the storage error is printed and kept (module docstring)."""
    text = (to_json(report) + "\n").encode()
    path = out_dir / "report.json"
    try:
        _write_new(path, text)
        return path
    except OSError as exc:
        error = f"cannot write {path}: {exc.strerror or exc}"
    fallback = fallback_dir() / f"{out_dir.name or 'run'}-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}-report.json"
    try:
        fallback.parent.mkdir(parents=True, exist_ok=True)
        _write_new(fallback, text)
    except OSError as exc:
        error += f"; the fallback {fallback} failed too: {exc.strerror or exc}"
        fallback = None
    message = f"storage error: {error}" + (f"; the report is in {fallback}" if fallback else "; no report was kept")
    STORAGE_ERRORS.append(message)
    print(f"pmsm-bench: {message}", file=sys.stderr)
    return fallback or path


def _write_new(path: Path, data: bytes) -> None:
    """Write `data` to `path` (replacing a regular file, refusing a symbolic link) and fsync it, so a
    full disk shows here and not later; a partial file is removed."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0), 0o644)
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]
        os.fsync(fd)
    except OSError:
        os.close(fd)
        try:
            os.unlink(path)
        except OSError:
            pass
        raise
    os.close(fd)
