"""Where a plan step is in the answer, and the typed error that names it."""

from __future__ import annotations

from hiwe.errors import PlanningError


class Where:
    """Where a step is: its 1-based step number and, for the text form, its line; formats message prefixes."""

    def __init__(self, step: int, line: int | None = None, text: str | None = None) -> None:
        self.step, self.line, self.text = step, line, text

    def __str__(self) -> str:
        if self.line is None:
            return f"step {self.step}"
        shown = self.text if self.text is not None and len(self.text) <= 80 else (self.text or "")[:77] + "..."
        return f"step {self.step} (line {self.line}: {shown!r})"

    def fail(self, cls: type[PlanningError], why: str) -> PlanningError:
        """An error of class ``cls`` whose message is ``why`` prefixed with this place; ``step`` / ``line`` set."""
        return cls(f"{self}: {why}", step=self.step, line=self.line)
