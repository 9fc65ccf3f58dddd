"""The one error type the command line turns into a one-line message."""

from __future__ import annotations


class OnboardError(Exception):
    """A failure the user can fix; ``str(error)`` is the whole line to print.

    The line names what is wrong and where (file, key, value). The command
    line prints it without a traceback and exits with status 2.
    """


class DetectorError(OnboardError):
    """A model that cannot be loaded or understood; the message names the file."""
