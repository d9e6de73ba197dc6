"""Simulated runs of `benchmarks/loop_closure.py`: the 4-row, 30 m orchard driven over and over.

The route drives the three alleys (1, 2, 3, 1, 2, 3, ...), each the other way than the one before,
turning in the headland, so every alley is seen again from the other direction a lap later:
repeated, alike rows. Start "a" is the first
alley's west end; start "b" the third alley's east end, driving the route the other way (a second
session of the same world, seed for seed, started elsewhere).
"""

from __future__ import annotations

WEST_M, EAST_M = -3.0, 33.0
ALLEYS_Y = (2.0, 6.0, 10.0)
SIM_SPEEDUPS = {"scan2d": {"enabled": False}, "gnss": {"enabled": False}}


def route(start: str, laps: int) -> list[list[float]]:
    """Waypoints (x, y): alleys 1, 2, 3 per lap, each alley driven the other way than the last,
    the headland leg from alley 3 back to alley 1 between laps; start "b" mirrors it."""
    points, east = [], False
    for _ in range(laps):
        for y in ALLEYS_Y:
            a, b = (EAST_M, WEST_M) if east else (WEST_M, EAST_M)
            points += [[a, y], [b, y]]
            east = not east
    if start == "b":
        points = [[WEST_M + EAST_M - x, ALLEYS_Y[0] + ALLEYS_Y[-1] - y] for x, y in points]
    return points


def repeated_rows_run(duration_s: float, seed: int, start: str = "a"):
    """The cached run folder (simulated on first use)."""
    from datasets.sim import cached_run

    laps = int(duration_s / 150) + 1  # one lap (124 m) takes about 170 s
    return cached_run("waypoints", duration_s, seed, world={"rows": 4, "row_length_m": 30.0},
                      trajectory={"waypoints_xy": route(start, laps), "stop_s": 0.5}, **SIM_SPEEDUPS)
