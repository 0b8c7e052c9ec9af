"""simworld's loop preset: a closed circuit of the outer streets, driven twice per session."""

from __future__ import annotations

import numpy as np
from mpr_simworld.drive import circuit_route
from mpr_simworld.presets import PRESETS, get_preset
from mpr_simworld.sessions import build_sessions
from mpr_simworld.world import generate_world
from scipy.spatial import cKDTree


def test_the_circuit_is_closed_and_made_of_streets() -> None:
    preset = get_preset("loop")
    world = generate_world(0, preset.world)
    ring = circuit_route(world.roads, preset.world.blocks_x, preset.world.blocks_y)
    assert ring[0] == ring[-1] and len(set(ring)) == len(ring) - 1
    edges = {tuple(sorted(e)) for e in world.roads.edges.tolist()}
    assert all(tuple(sorted(p)) in edges for p in zip(ring[:-1], ring[1:], strict=True))


def test_each_drive_goes_round_twice_and_revisits_its_places() -> None:
    _, sessions = build_sessions(get_preset("loop"), 0)
    assert [s.spec.name for s in sessions] == ["Loop01", "Loop02"]
    for s in sessions:
        xy = s.trajectory.xy[s.keyframes]
        half = len(xy) // 2
        first, second = xy[: half - 5], xy[half + 5 :]
        gap, _ = cKDTree(first).query(second)
        assert np.median(gap) < 5.0  # the second lap passes the first lap's keyframes
        assert s.trajectory.length > 2 * 250.0
    # the second drive keeps to the outer lane, 3.5 m from the first drive's
    gap, _ = cKDTree(sessions[0].trajectory.xy).query(sessions[1].trajectory.xy)
    assert 2.5 < np.median(gap) < 4.5


def test_the_other_presets_do_not_drive_a_circuit() -> None:
    assert [n for n, p in PRESETS.items() if p.circuit] == ["loop"]
    assert PRESETS["quickstart"].route_length == 1000.0


def test_the_study_preset_sits_between_quickstart_and_benchmark() -> None:
    from mpr_simworld.sessions import build_sessions

    study = get_preset("study")
    assert (study.ouster_azimuths, study.nuscenes_azimuths) == (1024, 1084)  # real densities
    _, sessions = build_sessions(study, seed=4)
    keyframes = sum(len(s.keyframes) for s in sessions)
    assert 1000 < keyframes < 4000, keyframes
    assert {s.spec.role for s in sessions} == {"database", "train_query", "test_query"}
