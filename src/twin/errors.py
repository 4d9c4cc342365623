"""Errors a user can cause: the CLI prints their message on one line and exits with status 2."""


class TwinError(Exception):
    """Base class for every error caused by user input (files, options, values)."""


class ModelError(TwinError):
    """A model file that is missing, malformed or lacks the named parts the code needs."""


class InputError(TwinError):
    """A bad option, value or data file."""
