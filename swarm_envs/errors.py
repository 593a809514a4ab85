"""One hierarchy of typed errors for every user-facing failure of the project.

Each message names what was wrong (file, key, argument), what was received and how to fix it,
in the manner of scikit-learn's parameter errors. Nothing here is raised with ``assert``.
"""

from __future__ import annotations

import difflib


class SwarmError(Exception):
    """Base class of every error this project raises on bad input."""


class MissionError(SwarmError, ValueError):
    """A mission file or mission name is invalid."""


class UnknownMissionError(MissionError, KeyError):
    """No shipped mission has this name and no file has this path."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class ActionError(SwarmError, ValueError):
    """Actions passed to an environment have the wrong shape or contain NaN."""


class EpisodeOverError(SwarmError, RuntimeError):
    """``step`` was called after the episode ended; call ``reset`` first."""


class ControllerError(SwarmError, ValueError):
    """A controller string or file does not parse or breaks the grammar."""


class DemonstrationError(SwarmError, ValueError):
    """A demonstration file is invalid for its mission."""


class DesignError(SwarmError, ValueError):
    """A designer or a design directory was given bad arguments."""


def did_you_mean(name: str, choices: list[str] | tuple[str, ...]) -> str:
    """Return " Did you mean 'x'?" for the closest choice, or an empty string."""
    close = difflib.get_close_matches(name, list(choices), n=1)
    return f" Did you mean {close[0]!r}?" if close else ""
