"""How much of a second core one Python process can use for population training: T independent populations
stepped by T Python threads at once, against one thread, in one process.

A population (services/population_serial.py) uses the second core only through torch's intra-op threads. The
other way to use it inside one process is a second Python thread (pipelining the update against the env
step, or two half-populations); that can only help as far as the work runs without the GIL. This measures the
ceiling directly: every thread trains its own population (no shared state, no locks of ours), torch at one
intra-op thread, after every population has warmed up (and built its compiled functions) on its own.
total rate(T threads) / rate(1 thread) near 1 means the threads take turns on one core.

    python -m bench.gil_ceiling --threads 2 [--compile] [--steps 5000] [--seeds 5]    (prints one JSON line)
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def measure(threads: int, compiled: bool, steps: int, seeds: int, warm: int = 2500,
            config: str = "configs/simple_tag/ecl_mad3pg.yaml", warmup_steps: int = 1000,
            extra: tuple[str, ...] = ()) -> dict:
    """Total member env steps/s of `threads` populations of `seeds` members, stepped concurrently."""
    import torch

    from common.config import load_config
    from services.population_serial import PopulationSerial

    torch.set_num_threads(1)
    pops = []
    with tempfile.TemporaryDirectory() as d:
        for t in range(threads):
            runs = Path(d) / f"t{t}"
            cfgs = [load_config(ROOT / config, [
                "env.kwargs.backend=vecmpe", f"seed={t * 100 + s}", f"run_id=m{s}", f"runs_dir={runs}",
                f"algo.compile={'true' if compiled else 'false'}", "train.eval_every=100000000",
                "train.checkpoint_every=100000000", f"train.total_steps={4 * (warm + steps)}",
                f"explore.warmup_steps={warmup_steps}", "train.torch_threads=1", *extra]) for s in range(seeds)]
            pops.append(PopulationSerial(cfgs, [runs / f"m{s}" for s in range(seeds)]))
        for p in pops:  # one after the other: builds and first replay fills are not timed
            while min(c.env_steps for c in p.counters) < warm:
                p.step()
        start = [p.counters[0].env_steps for p in pops]

        def train(p: PopulationSerial, n0: int) -> None:
            while p.counters[0].env_steps < n0 + steps:
                p.step()

        workers = [threading.Thread(target=train, args=(p, n0)) for p, n0 in zip(pops, start, strict=True)]
        t0 = time.perf_counter()
        for w in workers:
            w.start()
        for w in workers:
            w.join()
        wall = time.perf_counter() - t0
        updates = sum(p.pop.updates for p in pops)
        for p in pops:
            p.close()
    return {"threads": threads, "compiled": compiled, "seeds": seeds, "steps": steps,
            "member_steps_per_s": threads * seeds * steps / wall, "updates": updates, "wall_s": wall}


def main(argv: list[str] | None = None) -> int:
    from common.memory import retain_freed_memory

    retain_freed_memory()
    ap = argparse.ArgumentParser(prog="python -m bench.gil_ceiling", description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--compile", action="store_true")
    ap.add_argument("--steps", type=int, default=5000, help="timed env steps per member")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--warm", type=int, default=2500, help="untimed env steps per member first")
    ap.add_argument("--warmup-steps", type=int, default=1000, help="explore.warmup_steps (random actions)")
    a = ap.parse_args(argv)
    if a.threads < 1 or a.steps < 1 or a.seeds < 1 or a.warm < 0:
        ap.error("--threads, --steps and --seeds must be >= 1 and --warm >= 0")
    print(json.dumps(measure(a.threads, a.compile, a.steps, a.seeds, a.warm, warmup_steps=a.warmup_steps)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
