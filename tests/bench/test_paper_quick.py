"""`goalmotion bench paper --quick`: the harness runs end to end and fills every column (a smoke
test of the benchmark's plumbing; it asserts no thresholds)."""

import json
import subprocess
import sys

import pytest

from bench.paper_report import OUR_COLUMNS, PAPER_COLUMNS

pytestmark = pytest.mark.timeout(900)  # the fixture's run is timed with the first test


@pytest.fixture(scope="module")
def quick(tmp_path_factory, mocap_dir, settings):
    if not (settings.scenes_dir / "polyhaven_wooden_bookshelf_worn").exists():
        pytest.skip("the scene meshes are not here")
    out = tmp_path_factory.mktemp("bench-paper")
    run = subprocess.run(
        [sys.executable, "-m", "cli.app", "bench", "paper", "--quick", "--json", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    return json.loads(run.stdout), out


def test_every_column_of_every_reach_table_is_produced(quick):
    res, _ = quick
    assert set(res["sets"]) == {"reach-random", "reach-novel", "reach-real"}
    for name, table in res["sets"].items():
        methods = {r["method"] for r in table["rows"]}
        assert {"single-stage", "non-learned baseline"} <= methods, name
        has_gt = name != "reach-real"
        for row in table["rows"]:
            for key, _, _ in (*PAPER_COLUMNS, *OUR_COLUMNS):
                if key.startswith("fid") and row["episodes"] < 2:
                    continue  # a Frechet distance needs two motions at least
                gt_only = key in ("fid", "hand_jpe_cm", "mjpe_cm", "root_err_cm")
                if gt_only and not has_gt:
                    assert row[key] is None, (name, row["method"], key)
                elif key != "seconds_total" or row["method"] != "captured motion":
                    assert row[key] is not None, (name, row["method"], key)
        if has_gt:
            assert len(table["fid_references"]) == 3


def test_time_diversity_sweep_and_tasks_are_reported(quick):
    res, out = quick
    ours = next(r for r in res["sets"]["reach-random"]["rows"] if r["method"].startswith("ours ("))
    assert ours["seconds_stage1"] > 0 and ours["seconds_stage2"] > 0
    assert res["diversity_cm"]["non-learned baseline"] == 0.0  # deterministic by construction
    assert res["diversity_cm"]["single-stage"] > 0
    assert [r["stage1_steps"] for r in res["sweep"]] == [5, 15, 100]
    assert set(res["tasks"]) == {"climb", "sit"}  # (contact: the full run only)
    md = (out / "benchmark.md").read_text()
    for title in ("Table 1", "Table 4", "Table 5", "Table 2", "Sit", "Targets"):
        assert title in md
    for png in (
        "bench_success_vs_steps.png",
        "bench_time_per_sample.png",
        "bench_fid_vs_success.png",
    ):
        assert (out / "img" / png).stat().st_size > 1000
    gifs = list((out / "img" / "gallery").glob("*.gif"))
    assert gifs and all(g.stat().st_size > 1000 for g in gifs)  # drawn by the web viewer
