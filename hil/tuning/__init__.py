"""Tuning a controller's gains on a campaign (`pmsm-bench tune`): the search space its gains dataclass declares
(space), one trial on the campaign engine (trial), the Optuna study (study); docs/tuning.md."""
