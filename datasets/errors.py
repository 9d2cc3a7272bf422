"""The data layer's exception and warning: one error class, one warning class.

:class:`DataError` is raised for input that cannot be loaded; it names the
file, the 1-based row (the header is row 1) and the column. :class:`DataWarning`
flags input that loads but looks wrong, such as a pressure that seems to be in
the wrong unit.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["DataError", "DataWarning", "Problem"]

#: How many problems a :class:`DataError` message lists before it summarizes.
MAX_LISTED = 20


@dataclass(frozen=True)
class Problem:
    """One validation problem: where it is and what is wrong.

    Attributes
    ----------
    row : int
        1-based row of the table; the header is row 1, the first data row 2.
    column : str or None
        Column name as written in the file (``None`` for a whole-row problem).
    message : str
        What is wrong and what is allowed.
    """

    row: int
    column: str | None
    message: str

    def format(self, source: str) -> str:
        """Return ``"<source>, row <n>, column '<col>': <message>"``."""
        where = f"{source}, row {self.row}"
        if self.column is not None:
            where += f", column '{self.column}'"
        return f"{where}: {self.message}"


class DataError(ValueError):
    """Input that cannot be loaded. Nothing is returned when this is raised.

    The message starts with the first problem found, written as
    ``"<file>, row <n>, column '<col>': <what is wrong>"``, and lists the
    others after it (up to :data:`MAX_LISTED`).

    Attributes
    ----------
    source : str
        The file (or ``"<DataFrame>"``) that was being read.
    problems : tuple of Problem
        Every problem found, in row order within each validation pass.
    row, column : int, str or None
        Row and column of the first problem.
    """

    def __init__(self, source: str, problems: list[Problem] | tuple[Problem, ...]):
        if not problems:
            raise ValueError("DataError needs at least one problem")
        self.source = str(source)
        self.problems = tuple(problems)
        self.row = self.problems[0].row
        self.column = self.problems[0].column
        lines = [self.problems[0].format(self.source)]
        rest = self.problems[1:]
        if rest:
            lines.append(f"{len(rest)} more problem(s):")
            lines += ["  " + p.format(self.source) for p in rest[:MAX_LISTED]]
            if len(rest) > MAX_LISTED:
                lines.append(f"  ... and {len(rest) - MAX_LISTED} more")
        super().__init__("\n".join(lines))


class DataWarning(UserWarning):
    """Input that loads but looks suspicious (for example, a pressure in the wrong unit)."""
