"""User-facing errors: each names the thing that was wrong and what to do about it; `exit_text` says how
a child process ended, for the messages that report one."""

import signal


class BenchError(Exception):
    """An error caused by user input or the environment; the CLI prints it without a traceback and exits
    with hil.commands.status.BAD_INPUT."""


class ConfigError(BenchError):
    """A bad configuration value; `key` is the dotted config key (e.g. ``controller.k1``)."""

    def __init__(self, key: str, problem: str, hint: str = "") -> None:
        self.key = key
        self.problem = problem
        self.hint = hint
        message = f"{key}: {problem}"
        if hint:
            message += f" ({hint})"
        super().__init__(message)


def exit_text(status: int) -> str:
    """How a finished child process ended, from its exit status as subprocess (`returncode`) and
    multiprocessing (`exitcode`) give it: −N is "killed by signal N (NAME)", else "exited with status N"."""
    if status < 0:
        return f"killed by signal {-status} ({signal.Signals(-status).name})"
    return f"exited with status {status}"
