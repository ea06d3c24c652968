"""The project's own error type: one line that names the problem and the fix."""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class RewardlabError(Exception):
    """Bad input or corrupt results. The CLI prints ``str(err)`` on one line and exits 2."""

    def __init__(self, problem: str, fix: str = "") -> None:
        self.problem = problem
        self.fix = fix
        sep = " " if problem.rstrip().endswith((".", "?", "!")) else "; "
        text = problem if not fix else f"{problem}{sep}{fix}"
        super().__init__(" ".join(text.split()))


class GridError(RewardlabError):
    """A grid file that cannot be read, parsed or validated."""


class ConfigError(RewardlabError):
    """A plugin parameter that is unknown, of the wrong type or out of range."""


class PluginError(RewardlabError):
    """An unknown plugin name or a plugin that fails to import."""


class ResultsError(RewardlabError):
    """A results folder or file that is missing, corrupt or inconsistent."""


class ContractError(RewardlabError):
    """A plugin that breaks the interface contract (shape, dtype, determinism, ...)."""


def did_you_mean(name: str, choices: Iterable[str]) -> str:
    """`` Did you mean 'x'?`` for the closest choice, or an empty string."""
    close = difflib.get_close_matches(name, list(choices), n=1, cutoff=0.6)
    return f" Did you mean '{close[0]}'?" if close else ""
