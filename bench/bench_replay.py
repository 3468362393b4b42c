"""Replay speed: sample(256) + update_priorities(256) per sampler and capacity, against cpprb; ingest rate.

For each sampler (uniform, per, clustered) and capacity 1e4, 1e5, 1e6 the table is filled to capacity with
MPE simple_tag-shaped joint transitions (4 agents, obs dim 16, 1 action field), given random priorities, and
timed over `iters` rounds of sample(256) + update_priorities(256). cpprb's C++ `PrioritizedReplayBuffer`, with
the same fields and capacity, does the same work in the same run; rounds alternate between the two so they
share machine noise. The clustered sampler runs more than `recluster_every` rounds, so its re-clustering cost
is inside the per-op time (amortised); one re-clustering is also timed on its own. Ingest: joint transitions
per second inserted in batches of 100 into a table that wraps (overwrites included). Targets
(docs/architecture.md): clustered at 1M at most half of cpprb's time; ingest at least 50k transitions/s.

    python -m bench.bench_replay            # full run, prints JSON
    python -m bench.bench_replay --quick    # 1e4 and 1e5 only, fewer rounds
"""

from __future__ import annotations

import json
import sys
import time

import cpprb
import numpy as np

from common.config import EnvConfig, ReplayConfig
from common.envs import env_spec
from common.replay import Table, make_table

SPEC = env_spec(EnvConfig("simple_tag"))  # the real simple_tag layout: 4 agents, obs 16/16/16/14, Discrete(5)
BATCH = 256
KINDS = ("uniform", "per", "clustered")


def bench_cfg(kind: str, capacity: int) -> ReplayConfig:
    """The project's replay config for `kind` at `capacity`, sampleable from the first row."""
    return ReplayConfig(kind=kind, capacity=capacity, min_size_to_sample=1)


def joint_batch(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    a, d = SPEC.n_agents, SPEC.max_obs_dim
    return {
        "obs": rng.standard_normal((n, a, d), dtype=np.float32),
        "act": rng.integers(0, 5, (n, a, 1)),
        "rew": rng.standard_normal((n, a), dtype=np.float32),
        "next_obs": rng.standard_normal((n, a, d), dtype=np.float32),
        "terminated": rng.random((n, a)) < 0.05,
        "truncated": np.zeros((n, a), dtype=bool),
    }


def cpprb_buffer(capacity: int, rng: np.random.Generator) -> cpprb.PrioritizedReplayBuffer:
    """cpprb's PER with the same fields, filled to capacity with random priorities."""
    a, d = SPEC.n_agents, SPEC.max_obs_dim
    env = {
        "obs": {"shape": (a, d)},
        "act": {"shape": (a, 1), "dtype": np.int16},
        "rew": {"shape": (a,)},
        "next_obs": {"shape": (a, d)},
        "terminated": {"shape": (a,), "dtype": np.bool_},
        "truncated": {"shape": (a,), "dtype": np.bool_},
    }
    rb = cpprb.PrioritizedReplayBuffer(capacity, env, alpha=0.6, eps=1e-6)
    fill(capacity, rng, lambda b: rb.add(**b))
    rb.update_priorities(np.arange(capacity), rng.exponential(1.0, capacity) ** 2)
    return rb


def fill(capacity: int, rng: np.random.Generator, sink) -> None:
    """Feed `capacity` random rows to `sink(batch)` in chunks (setup, not timed)."""
    chunk = min(capacity, 100_000)
    pool = joint_batch(chunk, rng)
    for start in range(0, capacity, chunk):
        sink({k: v[: min(chunk, capacity - start)] for k, v in pool.items()})


def ours_round(table: Table, rng: np.random.Generator, td: np.ndarray) -> None:
    s = table.sample(BATCH, rng, beta=0.4)
    table.update_priorities(s.slots, s.generations, td)


def cpprb_round(rb: cpprb.PrioritizedReplayBuffer, td: np.ndarray) -> None:
    s = rb.sample(BATCH, beta=0.4)
    rb.update_priorities(s["indexes"], td)


def timed(fn, tds: np.ndarray) -> float:
    t0 = time.perf_counter()
    for td in tds:
        fn(td)
    return time.perf_counter() - t0


def compare(kind: str, capacity: int, rb, iters: int, rng: np.random.Generator) -> dict:
    """ms per sample+update for one of our samplers and cpprb, alternating in 8 chunks of `iters` rounds."""
    table = make_table(bench_cfg(kind, capacity), SPEC)
    fill(capacity, rng, table.insert)
    slots = np.arange(capacity)
    table.update_priorities(slots, table.storage.generation[slots], rng.exponential(1.0, capacity) ** 2)
    tds = rng.exponential(1.0, (iters, BATCH)) ** 2
    for td in tds[:20]:  # warm-up (and the clustered sampler's first clustering)
        ours_round(table, rng, td)
        cpprb_round(rb, td)
    ours = theirs = 0.0
    for chunk in np.array_split(tds, 8):
        ours += timed(lambda td: ours_round(table, rng, td), chunk)
        theirs += timed(lambda td: cpprb_round(rb, td), chunk)
    out = {"ours_ms": 1e3 * ours / iters, "cpprb_ms": 1e3 * theirs / iters, "rounds": iters}
    out["ratio_ours_over_cpprb"] = out["ours_ms"] / out["cpprb_ms"]
    if kind == "clustered":
        t0 = time.perf_counter()
        table.sampler.recluster()
        out["recluster_ms"] = 1e3 * (time.perf_counter() - t0)
        out["reclusters_during_timing"] = int(table.sampler.n_reclusters) - 2
    return {k: round(v, 4) if isinstance(v, float) else v for k, v in out.items()}


def ingest(kind: str, rng: np.random.Generator, rows: int, capacity: int = 100_000) -> float:
    """Joint transitions per second inserted in batches of 100 (the batches are pre-built)."""
    table = make_table(bench_cfg(kind, capacity), SPEC)
    pool = [joint_batch(100, rng) for _ in range(50)]
    t0 = time.perf_counter()
    for i in range(rows // 100):
        table.insert(pool[i % len(pool)])
    return rows / (time.perf_counter() - t0)


def run(quick: bool = False) -> dict:
    rng = np.random.default_rng(0)
    capacities = (10_000, 100_000) if quick else (10_000, 100_000, 1_000_000)
    iters = 1200 if quick else 2400  # > recluster_every, so the clustered time includes re-clustering
    results: dict = {"batch_size": BATCH, "sample_update": {}, "ingest_per_s": {}}
    for capacity in capacities:
        rb = cpprb_buffer(capacity, rng)
        for kind in KINDS:
            results["sample_update"][f"{kind}/{capacity}"] = compare(kind, capacity, rb, iters, rng)
    for kind in KINDS:
        results["ingest_per_s"][kind] = round(ingest(kind, rng, 50_000 if quick else 300_000))
    return results


if __name__ == "__main__":
    print(json.dumps(run(quick="--quick" in sys.argv[1:]), indent=1))
