"""The user-facing error type (and its "busy" kind, which a retry can cure)."""


class H4loError(Exception):
    """A user mistake or bad input: its message is one line naming what was wrong and where.

    The CLI prints it as ``error: <message>`` and exits with status 2, without a traceback.
    """


class BusyError(H4loError):
    """Another writer holds the session or folder; trying again later can succeed."""
