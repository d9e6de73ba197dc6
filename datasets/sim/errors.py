"""Exception types of the orchard simulator."""

from datasets.errors import OrchardError


class SimError(OrchardError):
    """A simulation cannot be set up or run as asked (bad scenario, pose, obstacle, output)."""
