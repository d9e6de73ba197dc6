"""Exception types of the mapping package."""

from datasets.errors import OrchardError


class MappingError(OrchardError):
    """A grid cannot be built or cleaned from the given input (bad scan, pose, polygon file)."""
