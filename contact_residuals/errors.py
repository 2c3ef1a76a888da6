"""The one exception type users see: a clear, one-line message about their input."""

from __future__ import annotations

__all__ = ["ContactResidualsError"]


class ContactResidualsError(ValueError):
    """Bad user input (file, robot name, array shape, value, ...).

    The command line prints ``error: <message>`` and exits with status 2; the message is
    always a single line that names the offending item.
    """
