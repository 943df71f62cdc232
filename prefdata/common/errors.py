"""The one exception type for errors a user can cause.

The CLI prints its message without a traceback and exits non-zero; library callers can catch it.
"""


class PrefDataError(Exception):
    """A problem with the user's input: a path, a parameter, a file's contents. The message says
    what was wrong and, where it helps, what to do."""
