"""The in-process stack sampler of `goalmotion bench profile`: it finds where time goes."""

import time

import numpy as np

from bench.profile import StackSampler, run_profile


def _python_loop(seconds: float) -> None:  # holds the GIL
    end = time.perf_counter() + seconds
    x = 0
    while time.perf_counter() < end:
        x += 1


def _native_call(seconds: float) -> None:  # NumPy releases the GIL inside the product
    a = np.random.default_rng(0).standard_normal((300, 300))
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        a @ a


def _root() -> None:
    _python_loop(0.3)
    _native_call(0.3)


def _outside() -> None:
    _python_loop(0.2)


def test_shares_follow_the_time_inside_the_root_only():
    with StackSampler(root="_root", interval=0.005) as sampler:
        _outside()  # not under the root: not counted
        _root()
    inclusive = dict(sampler.shares("inclusive", top=50))
    own = dict(sampler.shares("self", top=50))
    name = "tests/bench/test_profile.py:"
    assert 60 <= sampler.samples <= 130  # 0.6 s at 5 ms (fewer on a loaded machine)
    assert inclusive[name + "_root"] == 1.0
    assert name + "_outside" not in inclusive
    assert name + "test_shares_follow_the_time_inside_the_root_only" not in inclusive
    # both halves seen alike, the GIL-holding one and the native one
    assert 0.35 <= inclusive[name + "_python_loop"] <= 0.65
    assert 0.35 <= inclusive[name + "_native_call"] <= 0.65
    assert own[name + "_native_call"] >= 0.3  # the product is its caller's own time


def test_run_profile_times_every_round_and_samples_the_rest():
    calls = []

    def generate() -> dict:
        calls.append(1)
        return {"stage1": 0.1 * len(calls), "total": 0.2}

    res = run_profile(generate, warmup=1, rounds=3, sampled=2)
    assert len(calls) == 6
    assert res["seconds"]["stage1"] == {"mean": 0.3, "min": 0.2}  # rounds 2-4
    assert res["sampled_reaches"] == 2
