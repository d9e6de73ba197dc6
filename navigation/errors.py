"""Exception types of navigation, one per failure mode (the Nav2 / pyrobosim convention)."""

from datasets.errors import OrchardError


class NavigationError(OrchardError):
    """Base of the errors navigation raises on purpose."""


class StartOutsideMap(NavigationError):
    """The start pose lies outside the costmap."""


class GoalOutsideMap(NavigationError):
    """The goal pose lies outside the costmap."""


class StartOccupied(NavigationError):
    """The start lies in a lethal, inscribed or unknown cell (and no free cell is within the snap tolerance)."""


class GoalOccupied(NavigationError):
    """The goal lies in a lethal, inscribed or unknown cell (and no free cell is within the snap tolerance)."""


class NoPathFound(NavigationError):
    """Start and goal are free but not connected through traversable cells."""


class UnknownPlanner(NavigationError):
    """A planner name that is not registered."""


class MissionError(NavigationError):
    """A waypoint file cannot be read or holds invalid waypoints."""


class LocalisationStartError(NavigationError):
    """The localiser cannot start at the mission's start (outside the map, inside an obstacle)."""


class NoTreeRows(NavigationError):
    """A row-coverage route asked of a map in which no tree rows are found."""


class StartTrapped(NavigationError):
    """The robot's footprint at the start overlaps an obstacle, or no short manoeuvre gets it out."""
