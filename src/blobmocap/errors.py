"""The one error type that reaches the user as a single line with exit code 2."""

from __future__ import annotations

from pathlib import Path


class InputError(Exception):
    """Bad input from the user: names the file (or option) and the problem.

    The CLI prints ``blobmocap: error: <where>: <problem>`` and exits with code 2.
    """

    def __init__(self, where: str | Path, problem: str) -> None:
        self.where = str(where)
        self.problem = problem
        super().__init__(f"{self.where}: {problem}")

    def __reduce__(self):
        # pickled whole (a Ray task's error comes back to the CLI as this, not as a traceback)
        return (type(self), (self.where, self.problem))
