"""Errors that the command line reports as one line, without a traceback."""


class GinsError(Exception):
    """A problem with the user's input (file, data, option) that the user can fix.

    The message names the file and the problem; the CLI prints it and exits 2.
    """


class InputError(GinsError):
    """A file that is missing, of the wrong format, or with unusable data."""
