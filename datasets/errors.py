"""Exception types of the toolkit's data layer.

`OrchardError` is the base of every package's errors: the command boundary turns it into one
line on stderr and exit status 1.
"""


class OrchardError(Exception):
    """Base of all errors the toolkit raises on purpose; the message names the bad input."""


class ConfigError(OrchardError):
    """A configuration file or value is invalid."""


class DatasetError(OrchardError):
    """An input file or folder cannot be read as the format it claims to be."""


class TopicError(DatasetError):
    """A requested topic is missing, or a topic cannot be chosen unambiguously."""


class MapFileError(DatasetError):
    """A map_server map (yaml + image) cannot be loaded or saved."""
