"""Errors meant for the user: one clear sentence, exit code 2, no traceback."""


class UserError(Exception):
    """Bad input or a refused request; the message is shown as is."""
