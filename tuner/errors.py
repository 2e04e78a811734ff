"""Exception types that the command line maps to exit status 2 (bad input)."""

__all__ = ["ConfigError", "InputError"]


class InputError(ValueError):
    """Bad input from the user: a setting, an argument or a file.

    The message is one line and names what is wrong; the command line prints it
    and exits with status 2.
    """


class ConfigError(InputError):
    """A configuration file that cannot be read or does not match its schema."""
