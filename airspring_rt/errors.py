"""The project's error tree, rooted in one class (as python-can roots its errors in ``CanError``).

Errors are for the set-up path (configuration, scenario files, command-line use). Nothing in
this tree is ever raised through the control loop: faults detected while running become
interlock inputs and events instead.
"""

from __future__ import annotations


class AirspringError(Exception):
    """Root of every error this project raises on purpose."""


class ConfigError(AirspringError):
    """A configuration or scenario file is wrong.

    The message names the file, the line (when known), the dotted key, what was found and
    what is allowed, so an operator can fix the file without reading code.
    """

    def __init__(
        self,
        file: str,
        key: str,
        problem: str,
        *,
        found: object = None,
        allowed: str | None = None,
        line: int | None = None,
    ) -> None:
        self.file = file
        self.key = key
        self.problem = problem
        self.found = found
        self.allowed = allowed
        self.line = line
        where = f"{file}:{line}" if line is not None else file
        text = f"{where}: {key or '<top level>'}: {problem}"
        if found is not None:
            text += f"; found {found!r}"
        if allowed:
            text += f"; allowed: {allowed}"
        super().__init__(text)


class DesignError(AirspringError):
    """A physical design computation has no meaningful answer (e.g. a negative pressure)."""
