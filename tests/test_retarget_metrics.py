"""The retargeting metrics (kinrig.retarget.metrics) on hand-made cases whose answers are known: a foot that
slides by a known amount, a clip that dips through the floor, a joint driven past its range, a noisy path."""

from __future__ import annotations

import numpy as np
import pytest

from kinrig.retarget import metrics

UP = np.array([0.0, 0.0, 1.0])
FPS = 100.0
LEG = 0.5


def test_contact_rule_needs_low_and_slow_then_fills_gaps_and_drops_blips() -> None:
    frames = 60
    height = np.full(frames, 0.01)  # on the ground (in model units; the threshold is 0.1 L = 0.05)
    speed = np.zeros(frames)
    speed[20:30] = 1.0  # a step: 2 L/s, not planted
    height[40:45] = 0.2  # held still in the air: not planted
    speed[10:12] = 1.0  # a 2-frame blip of speed inside a stance: filled (shorter than 0.05 s = 5 frames)
    height[50:55] = 0.2
    speed[56:60] = 1.0  # 50..55 in the air, then moving: frame 55 alone planted, a 1-frame run: dropped
    planted = metrics.contact_frames(height, speed, LEG, FPS)
    assert metrics.runs(planted) == [(0, 20), (30, 40), (45, 50)]


def test_a_foot_sliding_by_a_known_amount_skates_at_that_speed() -> None:
    """A foot planted for 50 frames that slides 0.1 model units over them (along x, while bobbing in z, which
    is not horizontal) skates at 0.1 / 0.5 s = 0.2 units/s = 0.4 L/s; the capture's still foot at 0."""
    frames = 50
    t = np.arange(frames) / FPS
    path = np.stack([0.2 * t, np.zeros(frames), 0.05 * np.sin(20 * t)], axis=1)
    speed = metrics.horizontal_speed(path, UP, FPS)
    np.testing.assert_allclose(speed, 0.2, rtol=1e-12)
    mean, largest = metrics.skate(speed, np.ones(frames, dtype=bool), LEG)
    assert mean == pytest.approx(0.4) and largest == pytest.approx(0.4)
    assert metrics.skate(np.zeros(frames), np.ones(frames, dtype=bool), LEG) == (0.0, 0.0)
    assert all(np.isnan(metrics.skate(speed, np.zeros(frames, dtype=bool), LEG)))


def test_a_clip_that_dips_through_the_floor() -> None:
    """The lowest point 0.02 units below the ground at frame 7 (0.04 L), above it elsewhere: penetration 0.04 L
    at frame 7; where the foot is planted and 0.01 above the ground it floats 0.02 L."""
    ground = 0.3
    lowest = np.full(12, ground + 0.01)
    lowest[6:9] = [ground - 0.01, ground - 0.02, ground]
    depth, frame = metrics.penetration(lowest, ground, LEG)
    assert depth == pytest.approx(0.04) and frame == 7
    planted = np.zeros(12, dtype=bool)
    planted[:4] = True
    assert metrics.floating(lowest, planted, ground, LEG) == pytest.approx((0.02, 0.02))
    assert metrics.penetration(np.full(5, ground + 1.0), ground, LEG) == (0.0, 0)


def test_a_joint_driven_past_its_range() -> None:
    angles = np.zeros((6, 3))
    angles[:, 0] = np.linspace(0, 50, 6)  # range [-45, 45]: 5 degrees over at the last frame
    angles[2, 2] = -33.0  # range [-30, 30]: 3 over
    lower, upper = np.array([-45.0, -np.inf, -30.0]), np.array([45.0, np.inf, 30.0])
    assert metrics.limit_excess(angles, lower, upper) == pytest.approx((5.0, 5, 0))
    angles[:, 1] = 1e6  # no range: never over
    assert metrics.limit_excess(angles, lower, upper)[0] == pytest.approx(5.0)


def test_joint_speeds_and_their_excess_over_a_limit() -> None:
    angles = np.zeros((5, 2))
    angles[:, 0] = [0, 1, 2, 5, 6]  # degrees: 300 deg/s between frames 2 and 3 at 100 fps
    angles[:, 1] = [0, 2, 4, 6, 8]  # 200 deg/s throughout
    speeds = metrics.joint_speeds(angles, FPS)
    np.testing.assert_allclose(speeds[:, 0], [100, 100, 300, 100])
    assert metrics.speed_excess(speeds, np.array([250.0, np.inf])) == pytest.approx((50.0, 3, 0))
    assert metrics.speed_excess(speeds, np.array([np.inf, 150.0])) == pytest.approx((50.0, 1, 1))


def test_a_noisy_path_has_the_jitter_of_its_noise() -> None:
    """A path smooth up to second order has no third difference; noise ±a every other frame has
    |Δ³| = |−a − 3a − 3a − a| = 8a in every frame, so J = 8a / L; a cubic c·t³ (t in frames) has Δ³ = 6c."""
    frames = np.arange(200, dtype=float)
    smooth = np.stack([0.01 * frames, 0.002 * frames**2, np.full(200, 0.4)], axis=1)
    noise = np.zeros((200, 3))
    noise[:, 1] = 0.003 * (-1.0) ** frames
    cubic = np.stack([1e-6 * frames**3, np.zeros(200), np.zeros(200)], axis=1)
    jitter = metrics.jitter(np.stack([smooth, smooth + noise, cubic], axis=1), LEG)
    np.testing.assert_allclose(jitter, [0.0, 8 * 0.003 / LEG, 6e-6 / LEG], atol=1e-12)
    assert metrics.jitter(np.zeros((3, 2, 3)), LEG).tolist() == [0.0, 0.0]


def test_leg_length_is_the_roots_height_above_the_feet() -> None:
    feet = np.array([[0.1, 0.0, 0.05], [-0.1, 0.0, 0.07]])
    assert metrics.leg_length(np.array([0.0, 0.0, 0.46]), feet, UP) == pytest.approx(0.4)
