"""Errors that the command line turns into exit codes."""


class UsageError(Exception):
    """Bad usage or unreadable input: exit code 2 with a one-line reason."""
