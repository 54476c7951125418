"""`goalmotion bench speed`'s paired comparison of two configurations' successes."""

from bench.speed import paired


def _rows(outcomes: dict[tuple[int, int], float]) -> list[dict]:
    return [{"episode": e, "seed_k": k, "success": s} for (e, k), s in outcomes.items()]


def test_the_same_outcomes_differ_by_nothing():
    a = _rows({(e, k): float((e + k) % 3 > 0) for e in range(10) for k in range(3)})
    p = paired(a, a)
    assert p == {
        "pairs": 30,
        "success_diff_pts": 0.0,
        "ci95_pts": [0.0, 0.0],
        "only_base": 0,
        "only_this": 0,
    }


def test_a_loss_on_some_episodes_is_counted_and_bounded():
    base = {(e, k): 1.0 for e in range(20) for k in range(2)}
    other = dict(base) | {(0, 0): 0.0, (0, 1): 0.0, (5, 1): 0.0, (7, 0): 0.0}
    other[(3, 0)] = 1.0
    base[(3, 0)] = 0.0  # one pair only the other gets right
    p = paired(_rows(base), _rows(other))
    assert p["pairs"] == 40 and p["only_base"] == 4 and p["only_this"] == 1
    assert p["success_diff_pts"] == -7.5  # (1 - 4) / 40
    lo, hi = p["ci95_pts"]
    assert lo < -7.5 < hi <= 2.5  # resampled by episode: never above one win's worth


def test_only_the_pairs_both_ran_are_compared():
    base = _rows({(e, 0): 1.0 for e in range(4)})
    other = _rows({(e, 0): 0.0 for e in range(2)})  # the first two episodes only
    p = paired(base, other)
    assert p["pairs"] == 2 and p["success_diff_pts"] == -100.0
