"""Way-point switching (30)-(32)."""

import pytest

from nodes.math.switching import Switching, epsilon, eta, is_final

W = ((25.0, 0.0), (50.0, 0.0), (50.0, -25.0))
R = (5.0, 10.0)


def test_eta_transitions():
    assert eta((0.0, 0.0), 0, W, R) == 0
    assert eta((20.0, 0.0), 0, W, R) == 1  # on the boundary ||p - p_i|| = eps_i
    assert eta((19.99, 0.0), 0, W, R) == 0
    assert eta((25.0, 0.0), 1, W, R) == 1  # inside ball 0 but sigma = 1 looks at ball 1
    assert eta((45.0, 8.0), 1, W, R) == 2
    assert eta((50.0, -25.0), 2, W, R) == 2  # the last point is absorbing
    assert eta((0.0, 0.0), 2, W, R) == 2


def test_one_transition_per_evaluation_and_final_mode():
    s = Switching.create([(0.0, 0.0), (0.0, 0.0), (10.0, 0.0)], [5.0, 5.0, 5.0])
    s = s.step((0.0, 0.0))
    assert s.sigma == 1 and not s.final
    s = s.step((0.0, 0.0))
    assert s.sigma == 2 and s.final and s.p_sigma == (10.0, 0.0)
    assert is_final(2, 3) and not is_final(1, 3)


def test_straight_run_visits_balls_in_order():
    s = Switching.create(W, R)
    order = []
    path = [(x, 0.0) for x in range(0, 51)] + [(50.0, -y) for y in range(0, 26)]
    for p in path:
        before = s.sigma
        s = s.step(p)
        if s.sigma != before:
            order.append((before, p))
    assert [i for i, _ in order] == [0, 1]
    assert order[0][1] == (20, 0.0) and order[1][1] == (40, 0.0)
    assert s.final and s.distance((50.0, -25.0)) == 0.0


def test_radii_validation():
    assert epsilon([5.0, 5.0, 1.0], 3) == (5.0, 5.0)
    assert epsilon([], 1) == ()
    with pytest.raises(ValueError, match="epsilon"):
        epsilon([5.0], 3)
    with pytest.raises(ValueError, match="positive"):
        Switching.create(W, (5.0, 0.0))
