"""The presets of ``mpr data synth``: town size, route, sessions and sensor resolution."""

from __future__ import annotations

from dataclasses import dataclass, field

from mpr.errors import MprError

from .world import WorldConfig


@dataclass(frozen=True)
class SessionSpec:
    """One drive: a sequence of legs along the shared route, on one day.

    A leg (start, end, lane) drives the route between two fractions of its length (end <
    start drives it backwards, i.e. with the opposite heading) in lane 0 (inner) or 1 (outer).
    On a circuit (``Preset.circuit``) the fractions count laps: (0, 2, 0) drives it twice.
    ``change`` scales how much the scene differs from the database session (0 = identical).
    """

    name: str
    role: str  # database | train_query | test_query
    day: int
    hour: float
    legs: tuple[tuple[float, float, int], ...]
    change: float = 1.0
    traffic: int = 6


@dataclass(frozen=True)
class Preset:
    """Everything a preset fixes besides the seed and the output format."""

    name: str
    world: WorldConfig
    route_length: float  # metres of the database route
    sessions: tuple[SessionSpec, ...]
    keyframe_every: int = 5  # poses at 10 Hz; every n-th one is a keyframe
    speed: float = 9.0  # m/s cruising speed
    ouster_azimuths: int = 1024
    nuscenes_azimuths: int = 1084
    radar_range_bins: int = 3360
    radar_max_range: float = 160.0
    scene_samples: int = 40  # keyframes per nuScenes scene
    radar_sweeps: int = 7  # single-chip radar sweeps per keyframe and channel
    day_cut: float = 1.0  # test-query sessions start on this day or later
    extra: dict[str, float] = field(default_factory=dict)
    circuit: bool = False  # the route is the closed circuit of the outer streets (laps)


def _sessions(test_repeat: int) -> tuple[SessionSpec, ...]:
    out = [
        SessionSpec("Sim01", "database", 0, 9.0, ((0.0, 1.0, 0),), change=0.0),
        SessionSpec("Sim02", "train_query", 0, 15.0, ((0.0, 0.7, 1),)),
        SessionSpec("Sim03", "test_query", 2, 10.0, ((0.0, 1.0, 1), (1.0, 0.55, 0))),
    ]
    for i in range(1, test_repeat):
        out.append(
            SessionSpec(f"Sim{3 + i:02d}", "test_query", 2 + i, 11.0,
                        ((1.0, 0.0, 0),) if i % 2 else ((0.0, 1.0, 0),))
        )  # fmt: skip
    return tuple(out)


PRESETS: dict[str, Preset] = {
    "quickstart": Preset(
        name="quickstart",
        world=WorldConfig(blocks_x=4, blocks_y=3),
        route_length=1000.0,
        sessions=_sessions(1),
        keyframe_every=7,
        ouster_azimuths=256,
        nuscenes_azimuths=360,
        radar_range_bins=3360,
        radar_max_range=120.0,
        radar_sweeps=7,
    ),
    "benchmark": Preset(
        name="benchmark",
        world=WorldConfig(blocks_x=8, blocks_y=6),
        route_length=5000.0,
        sessions=_sessions(3),
        keyframe_every=5,
        ouster_azimuths=1024,
        nuscenes_azimuths=1084,
        radar_range_bins=3360,
        radar_max_range=160.0,
    ),
}

#: Between the two: a 2.5 km route through a 6 x 4 block town, the database, training and two
#: test-query sessions, at the real sensors' densities (Ouster 64 x 1024, nuScenes 32 x 1084,
#: Navtech 3360 range bins over 160 m) so that findings and timings transfer; the study suites'
#: town (about 1.9 k keyframes).
PRESETS["study"] = Preset(
    name="study",
    world=WorldConfig(blocks_x=6, blocks_y=4),
    route_length=2500.0,
    sessions=_sessions(2),
    keyframe_every=5,
    ouster_azimuths=1024,
    nuscenes_azimuths=1084,
    radar_range_bins=3360,
    radar_max_range=160.0,
)


#: Two drives that go round the same closed circuit twice: each revisits its own places (loop
#: closures at every second-lap scan); the second drive, a day later in the outer lane, is a
#: separate session to choose a loop threshold on.
PRESETS["loop"] = Preset(
    name="loop",
    world=WorldConfig(blocks_x=1, blocks_y=1),
    route_length=0.0,  # the circuit sets the length
    sessions=(
        SessionSpec("Loop01", "database", 0, 9.0, ((0.0, 2.0, 0),), change=0.0),
        SessionSpec("Loop02", "test_query", 1, 10.0, ((0.0, 2.0, 1),)),
    ),
    keyframe_every=10,
    ouster_azimuths=256,
    nuscenes_azimuths=360,
    radar_range_bins=1024,
    radar_max_range=60.0,
    radar_sweeps=3,
    circuit=True,
)


def get_preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise MprError(
            f"unknown simworld preset '{name}'; valid: {', '.join(PRESETS)}"
        ) from None
