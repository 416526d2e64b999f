"""A pip-installed copy works away from the checkout: the wheel carries the DBC and the built-in scenarios.

The wheel is built from this checkout and installed without dependencies into a fresh venv; the
dependencies (the same pinned versions) come from the test's own environment through a path entry
that does not activate that environment's editable install of this project.
"""

from __future__ import annotations

import json
import os
import site
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
#: the subprocesses see no PYTHONPATH: only the installed copy may provide the project's packages
CLEAN_ENV = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    work = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(work), str(ROOT)],
                   check=True, capture_output=True, text=True, timeout=600, env=CLEAN_ENV)
    wheel = next(work.glob("pmsm_bench-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    assert "drivers/pmsm_bench.dbc" in names and "hil/scenarios/speed-step.toml" in names
    venv = work / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300, env=CLEAN_ENV)
    python = venv / "bin" / "python"
    subprocess.run([str(python), "-m", "pip", "install", "-q", "--no-deps", "--disable-pip-version-check", str(wheel)],
                   check=True, capture_output=True, text=True, timeout=600, env=CLEAN_ENV)
    target = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                 check=True, capture_output=True, text=True, env=CLEAN_ENV).stdout.strip())
    dependencies = [p for p in site.getsitepackages() + [sysconfig.get_paths()["purelib"]] if Path(p).is_dir()]
    (target / "test-dependencies.pth").write_text("\n".join(sorted(set(dependencies))) + "\n")
    return venv


def run(venv: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(venv / "bin" / "pmsm-bench"), *args], cwd=cwd, capture_output=True, text=True,
                          timeout=600, env={"PATH": f"{venv / 'bin'}:/usr/bin:/bin", "HOME": str(cwd)})


def test_version_and_a_builtin_scenario_run_from_outside_the_checkout(installed, tmp_path):
    version = run(installed, tmp_path, "--version")
    assert version.returncode == 0 and version.stdout.strip() == "pmsm-bench 0.1.0"
    where = subprocess.run([str(installed / "bin" / "python"), "-c", "import hil; print(hil.__file__)"],
                           cwd=tmp_path, capture_output=True, text=True, check=True, env=CLEAN_ENV).stdout
    assert where.startswith(str(installed)), where
    up = run(installed, tmp_path, "up", "speed-step", "--duration", "0.3", "--rerun", "off", "--no-progress",
             "--json", "--out", str(tmp_path / "run"))
    assert up.returncode in (0, 1), up.stderr
    report = json.loads(up.stdout)
    assert report["ticks"] == 300 and report["faults"] == []
    assert (tmp_path / "run" / "report.json").is_file()
