"""How a child process ended, in the words every message that reports one uses."""

import subprocess
import sys

import pytest

from hil.errors import exit_text


@pytest.mark.parametrize("code, text", [(0, "exited with status 0"), (3, "exited with status 3"),
                                        (-9, "killed by signal 9 (SIGKILL)"), (-15, "killed by signal 15 (SIGTERM)")])
def test_exit_text_names_the_status_or_the_signal(code, text):
    assert exit_text(code) == text


def test_exit_text_reads_a_real_child_killed_by_a_signal():
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    child.kill()
    assert exit_text(child.wait(30)) == "killed by signal 9 (SIGKILL)"
