"""The live simulator's pace against the wall clock, said while it runs.

A loaded machine runs `orchard-sim --live` slower than asked: the schedule gives up the time a
tick overran (simulated time runs slower, as Gazebo's) rather than step blind. The robot, its
sensors and its stamps (wall clock at the start plus simulated time) slow down with it, which a
user sees only as a slow robot: said at once when it has fallen `BEHIND_S` behind, then at most
every `interval_s` with the pace over that interval, while it keeps falling behind.
"""

from __future__ import annotations

BEHIND_S = 1.0   # simulated seconds behind the asked pace before the first line: one slow tick is not a slow run


class PaceNotice:
    """Rate-limited lines on a simulation that falls behind `real_time_factor` x real time."""

    def __init__(self, real_time_factor: float = 1.0, interval_s: float = 10.0, behind_s: float = BEHIND_S):
        self.real_time_factor, self.interval_s, self.behind_s = real_time_factor, interval_s, behind_s
        self._told: tuple[float, float, float] | None = None   # (sim_s, wall_s, slipped_s) at the last line

    def check(self, sim_s: float, wall_s: float, slipped_s: float) -> str | None:
        """The line due at simulated time `sim_s`, `wall_s` into the run, with `slipped_s` of wall
        time given up so far (the node's schedule), else None."""
        behind_s = slipped_s * self.real_time_factor   # simulated time the given-up wall time would have run
        if self._told is None:
            if behind_s < self.behind_s:
                return None
            since, first = (0.0, 0.0, 0.0), True
        else:
            since, first = self._told, False
            if wall_s - since[1] < self.interval_s or slipped_s <= since[2]:
                return None
        self._told = (sim_s, wall_s, slipped_s)
        sim_d, wall_d = sim_s - since[0], wall_s - since[1]
        pace = sim_d / wall_d if wall_d > 0 else 0.0
        lead = "falling behind real time (a loaded machine?)" if first else "still behind real time"
        stamps = ", its stamps as far behind this machine's clock" if self.real_time_factor == 1 else ""
        return (f"{lead}: {sim_d:.1f} s simulated in the {'first' if first else 'last'} {wall_d:.1f} s, {pace:.2f}x real time "
                f"(asked {self.real_time_factor:g}x); {behind_s:.1f} s behind in all{stamps}")
