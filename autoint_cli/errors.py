"""The one exception type the CLI turns into a one-line message and a non-zero exit."""


class UserError(Exception):
    """Bad input from the user (a file, a config value, a flag). The message names the file or
    key and the problem; the CLI prints ``autoint: error: <message>`` and exits with status 2."""
