"""The pace: time-optimal retiming, the limit guard, --pace, and the robot against the person."""

from __future__ import annotations

import numpy as np
import pytest

from moim.eval import imitation
from moim.retarget import retime
from moim.retarget.quality import slowdown_stats
from moim.retarget.settings import parse_pace

DT = 0.02
V = np.array([1.0, 2.0])  # [rad/s]
A = np.array([5.0, 10.0])  # [rad/s^2]


def _finite_limits(q: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    v = np.abs(np.diff(q, axis=0)).max(axis=0) / dt
    a = np.abs(np.diff(q, n=2, axis=0)).max(axis=0) / dt**2
    return v, a


@pytest.mark.parametrize(
    ("text", "factor"), [("fastest", None), ("realtime", 1.0), ("x2.5", 2.5), ("X1", 1.0)]
)
def test_parse_pace_valid(text, factor):
    assert parse_pace(text) == factor


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("x0.5", "must be a number >= 1"),
        ("xfast", "must be a number >= 1"),
        ("xinf", "must be a number >= 1"),
        ("slow", "is not a pace; valid: fastest, realtime, xF"),
        (2.0, "is not a pace"),
    ],
)
def test_parse_pace_refuses_with_the_valid_values(text, words):
    with pytest.raises(ValueError, match=words):
        parse_pace(text)


def test_time_optimal_keeps_the_limits_and_never_outruns_the_person():
    """A path too fast for joint 0 in its middle: only there is it slowed, every row keeps
    the speed and acceleration limits, and the source time never runs ahead of robot time."""
    st = np.arange(301) * DT  # 6 s of the person
    q = np.stack([0.3 * np.sin(st) + 1.2 * np.tanh((st - 3.0) / 0.15), 0.2 * np.cos(st)], 1)
    plan = retime.time_optimal(q, st, DT, V, A)
    v, a = _finite_limits(plan.q, DT)
    assert (v <= V * 1.01).all() and (a <= A * 1.01).all()
    step = np.diff(plan.source_time)
    assert step.min() >= 0 and step.max() <= DT * (1 + 1e-6)  # never faster than the person
    assert np.isclose(plan.source_time[-1], st[-1], atol=DT)
    # the path is the same path: at its own source times it matches the input spline
    back = np.stack([np.interp(plan.source_time, st, c) for c in q.T], 1)
    assert np.abs(back - plan.q).max() < 5e-3
    # at the flick joint 0 needs 8 rad/s against its 1 rad/s: the source advances 8x slower
    flick = np.abs(plan.source_time[1:] - 3.0) < 0.02
    assert step[flick].max() < DT / 6
    slow = slowdown_stats(plan.source_time, DT, st[-1])
    assert slow["max"] > 1.5  # the flick's second is slowed ...
    assert 1.0 <= slow["min"] < 1.05  # ... and away from it the person's pace is kept


def test_time_optimal_plays_a_slow_path_at_the_persons_pace():
    st = np.arange(251) * DT
    q = np.stack([0.2 * np.sin(st), 0.1 * np.cos(st)], 1)  # well inside the limits
    plan = retime.time_optimal(q, st, DT, V, A)
    # starting and ending at rest costs a few rows; the rest is the person's clock
    assert len(plan.q) - len(st) < 10


def test_limit_filter_follows_a_feasible_path_exactly_and_limits_a_fast_one():
    t = np.arange(200) * DT
    slow = np.stack([0.2 * (1 - np.cos(t)), 0.1 * (1 - np.cos(2 * t))], 1)  # starts at rest
    np.testing.assert_allclose(retime.limit_filter(slow, DT, V, A), slow, atol=1e-6)
    fast = np.stack([np.sign(np.sin(3 * t)), 0.5 * np.sin(8 * t)], 1)  # steps: far too fast
    out = retime.limit_filter(fast, DT, V, A)
    v, a = _finite_limits(out, DT)
    assert (v <= V * (1 + 1e-6)).all() and (a <= A * (1 + 1e-6)).all()
    assert np.abs(out - fast).max() > 0.5  # it had to leave the path


def test_slowdown_stats_per_stretch():
    st = np.concatenate([np.arange(50) * DT, 1.0 + np.arange(101) * DT / 2])  # 1 s at 1x, 1 s at 2x
    s = slowdown_stats(st, DT, 2.0)
    assert s["per_stretch"] == [1.0, 2.02] and s["min"] == 1.0 and s["max"] == 2.02  # + end row
    assert np.isclose(s["overall"], 150 * DT / 2.0) and s["stretch_s"] == 1.0


def _sites_and_person(n: int = 120, dt: float = DT):
    t = np.arange(n) * dt
    sites = np.zeros((n, 4, 3))
    sites[:, 0] = [0.0, 0.0, 0.36]
    sites[:, 1] = sites[:, 0] + 0.42 * np.stack([np.cos(t), np.sin(t), 0 * t], 1)
    sites[:, 2] = sites[:, 1] + [0.0, 0.0, 0.4]
    sites[:, 3] = sites[:, 2] + [0.0, 0.0, 0.126]
    person = np.concatenate([np.zeros((n, 1, 3)), sites[:, :3]], axis=1)  # thorax at the base
    return sites, person


def test_person_metrics_are_zero_for_a_perfect_imitation_and_measure_an_offset():
    sites, person = _sites_and_person()
    rows = imitation.PersonRows(points=person, source_time=np.arange(len(person)) * DT / 2)
    m = imitation.person_metrics(sites, sites, rows, DT)
    assert m["wrist_error_m"]["max"] < 1e-12 and m["elbow_error_m"]["max"] < 1e-12
    assert m["upper_arm_cos"]["min"] > 1 - 1e-12 and abs(m["lag_s"]) < 1e-9
    assert np.isclose(m["slowdown"]["overall"], 2.0)  # the person's clock ran at half speed
    moved = sites.copy()
    moved[:, 2] += [0.03, 0.0, 0.0]  # the robot's wrist 3 cm off, the reference exact
    m = imitation.person_metrics(moved, sites, rows, DT)
    assert (
        np.isclose(m["wrist_error_m"]["mean"], 0.03) and m["reference_wrist_error_m"]["max"] < 1e-12
    )
    assert m["forearm_cos"]["mean"] < 1.0 and m["elbow_error_m"]["max"] < 1e-12
    pooled = imitation.pooled_person_metrics([moved, sites], [sites, sites], [rows, rows], [DT, DT])
    assert np.isclose(pooled["wrist_error_m"]["mean"], 0.015)
    assert "Against the person" in imitation.person_summary(m)


def test_person_rows_follow_the_rollouts_rows():
    _, person = _sites_and_person(100)
    st = np.arange(100) * 0.01
    rows = imitation.person_rows(person, st, DT, first_row=10.0, rows=20, dt=DT / 2)
    np.testing.assert_allclose(rows.points[0], person[10])
    np.testing.assert_allclose(rows.points[2], person[11])
    np.testing.assert_allclose(rows.source_time[::2], st[10:20])
