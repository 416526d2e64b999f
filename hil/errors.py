"""User-facing errors: each names the thing that was wrong and what to do about it."""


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
