"""Config errors."""


class ConfigError(Exception):
    """A config file, preset or override is invalid; the message names the location.

    Deliberately not a ``ValueError``: raised inside pydantic validators it propagates as
    itself instead of being folded into a ``ValidationError``.
    """
