"""bench/population_timing.py: the one way the benchmarks build and clock an in-process population."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.population_timing import build, clock, train_steps

SETS = ["env.kwargs.backend=vecmpe", "explore.warmup_steps=50", "replay.min_size_to_sample=128",
        "train.eval_every=100000000", "train.checkpoint_every=100000000", "train.total_steps=100000"]


def test_members_get_the_given_seeds_and_the_clock_counts_steps_and_updates(tmp_path: Path) -> None:
    p = build("configs/simple_tag/matd3.yaml", SETS, [7, 9], tmp_path)
    try:
        assert [c.seed for c in p.cfgs] == [7, 9] and p.run_dirs == [tmp_path / "m0", tmp_path / "m1"]
        train_steps(p, 200)
        assert [c.env_steps for c in p.counters] == [200, 200]
        t = clock(p, steps=100)
        assert (t.steps, t.seeds) == (100, 2) and [c.env_steps for c in p.counters] == [300, 300]
        assert 0 < t.updates <= 100  # paper pacing: about 0.25 updates per env step
        assert t.member_steps_per_s == pytest.approx(200 / t.wall_s)
        timed = clock(p, seconds=0.2)
        assert timed.wall_s >= 0.2 and timed.steps >= 1
    finally:
        p.close()


def test_the_clock_wants_exactly_one_bound(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="steps or seconds"):
        clock(None, steps=1, seconds=1.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="steps or seconds"):
        clock(None)  # type: ignore[arg-type]
