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


def test_every_pair_runs_through_every_row_in_a_turning_order(monkeypatch):
    import numpy as np

    import bench.speed as S

    calls: list[tuple[str, int]] = []

    class Ep:
        def __init__(self, i):
            self.index, self.prep = i, type("P", (), {"offsets": None})()

    def run(pipe, ep, options, seed):
        calls.append((options["name"], seed))
        return [None]

    monkeypatch.setattr(S, "run_learned", run)
    monkeypatch.setattr(S, "positions", lambda s, off: np.zeros((2, 22, 3)))
    monkeypatch.setattr(S, "score", lambda ep, body, s, p: {"success": 1.0})
    rows = [S.Row(k, k, {"name": k}, None, n) for k, n in (("new", 3), ("a", 3), ("paper", 1))]
    S.run_interleaved([Ep(i) for i in range(3)], rows, None, seeds=2)
    assert [x["seed_k"] for x in rows[0].scored] == [0, 1, 0, 1, 0, 1]
    assert len(rows[2].scored) == 2  # the first episode only, at both seeds
    assert sorted(calls) == sorted(
        [(k, i + 1000 * s) for i in range(3) for s in range(2) for k in ("new", "a")]
        + [("paper", 0), ("paper", 1000)]
    )
    firsts = [calls[0][0], calls[3][0]]  # the first row run on the first two pairs
    assert firsts[0] != firsts[1]
