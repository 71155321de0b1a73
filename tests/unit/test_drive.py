"""The road under a moving wheel: block layout, speed profile, schedule, aliasing."""

from __future__ import annotations

import numpy as np
import pytest

from regen_graph.contract import ROAD_CHANNELS
from road_profile_node.drive import (
    DRIVE_CHANNELS,
    DriveError,
    RoadBlockSource,
    RoughnessSchedule,
    SpeedProfile,
)
from road_profile_node.road import RoadSpec


def test_blocks_join_up_whatever_the_chunking() -> None:
    spec = RoadSpec.from_class("C")
    a = RoadBlockSource(spec, 3, 1e-3, 50, SpeedProfile.constant(60 / 3.6))
    b = RoadBlockSource(spec, 3, 1e-3, 10, SpeedProfile.constant(60 / 3.6))
    whole = np.concatenate([a.block(k) for k in range(4)])
    parts = np.concatenate([b.block(k) for k in range(20)])
    np.testing.assert_allclose(whole, parts, rtol=0, atol=1e-12 * np.abs(whole).max())
    assert whole[0, 3] == pytest.approx(60 / 3.6 * 1e-3)  # first sample at t = dt


def test_speed_profile_distance_is_the_integral_of_speed() -> None:
    profile = SpeedProfile((0.0, 10.0), (10.0, 20.0))
    assert profile.distance(10.0) == pytest.approx(150.0)
    assert profile.distance(12.0) == pytest.approx(190.0)


def test_a_sampling_too_coarse_for_the_band_is_refused_with_the_numbers() -> None:
    spec = RoadSpec.from_class("C")
    with pytest.raises(DriveError, match=r"200 km/h.*aliases.*1768 Hz"):
        RoadBlockSource(spec, 1, 1e-3, 20, SpeedProfile.constant(200 / 3.6))
    RoadBlockSource(spec, 1, 1e-3, 20, SpeedProfile.constant(100 / 3.6))  # fine


def test_schedule_scales_the_road_by_the_root_of_phi0() -> None:
    spec = RoadSpec.from_class("B")
    schedule = RoughnessSchedule((0.0, 100.0), (4e-6, 64e-6), transition_m=5.0)
    a, _ = schedule.scale(np.array([10.0, 200.0]), spec.phi0)
    assert a == pytest.approx([1.0, 4.0])
    with pytest.raises(DriveError, match="as many segment starts"):
        RoughnessSchedule((0.0,), (4e-6, 64e-6))


@pytest.mark.parametrize(
    ("speed", "schedule"),
    [
        (SpeedProfile.constant(60 / 3.6), None),
        (SpeedProfile.constant(60 / 3.6), RoughnessSchedule((0.0, 300.0), (16e-6, 256e-6))),
        (SpeedProfile((0.0, 20.0), (10.0, 25.0)), None),
    ],
    ids=["constant", "schedule", "accelerating"],
)
def test_without_the_slope_the_elevation_distance_and_speed_are_the_same_to_the_bit(
    speed: SpeedProfile, schedule: RoughnessSchedule | None
) -> None:
    """The reference loop's road (``slope=False``, half the transforms) is the node's."""
    spec = RoadSpec.from_class("C")
    full = RoadBlockSource(spec, 5, 1e-3, 50, speed, schedule)
    drive = RoadBlockSource(spec, 5, 1e-3, 50, speed, schedule, slope=False)
    assert full.channels == ROAD_CHANNELS and drive.channels == DRIVE_CHANNELS
    for k in (0, 1, 599, 600, 1234):  # (chunks of 600 blocks)
        a, b = full.block(k), drive.block(k)
        assert b.shape == (50, len(DRIVE_CHANNELS))
        for j, name in enumerate(DRIVE_CHANNELS):
            np.testing.assert_array_equal(b[:, j], a[:, ROAD_CHANNELS.index(name)], name)
