"""Host calibration recorded beside every benchmark: how fast this machine is today, on three kinds of work.

The same machine type can differ from day to day (on 2026-12-17 a 2-vCPU host ran Python-bound work ~2.3x
slower than on 2026-12-16 while matmuls ran at the same rate), so an absolute rate (env steps/s, a suite's
projected hours) means something only beside the host's own figures measured in the same run:
- `python_mloops_per_s`: millions of iterations/s of a plain Python integer loop (interpreter speed);
- `baddbmm_gflops`: one-thread `torch.baddbmm` of a stacked 84x64 layer, 8 groups, batch 256 (BLAS speed);
- `mpe2_tag_steps_per_s`: random-action steps/s of mpe2's simple_tag_v3 (what an env worker does).
Ratios between benchmarks of one run do not need it; comparisons across runs do.
"""

from __future__ import annotations

import time

import numpy as np
import torch


def _python_loop(seconds: float) -> float:
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        x = 0
        for i in range(100_000):
            x += i
        n += 100_000
    return n / (time.perf_counter() - t0) / 1e6


def _baddbmm(seconds: float) -> float:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        g = torch.Generator().manual_seed(0)
        a, w, b = (torch.randn(8, 256, 84, generator=g), torch.randn(8, 84, 64, generator=g),
                   torch.randn(8, 1, 64, generator=g))
        for _ in range(20):
            torch.baddbmm(b, a, w)
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            for _ in range(50):
                torch.baddbmm(b, a, w)
            n += 50
        return 2 * 8 * 256 * 84 * 64 * n / (time.perf_counter() - t0) / 1e9
    finally:
        torch.set_num_threads(threads)


def _mpe2_tag(seconds: float) -> float:
    from mpe2 import simple_tag_v3

    env = simple_tag_v3.parallel_env(max_cycles=25, continuous_actions=False)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, term, trunc, _ = env.step({a: int(rng.integers(5)) for a in env.agents})
        n += 1
        if any(term.values()) or any(trunc.values()):
            env.reset()
    env.close()
    return n / (time.perf_counter() - t0)


def calibrate(seconds: float = 1.0) -> dict[str, float]:
    """The three host figures, each measured for about `seconds`."""
    return {"python_mloops_per_s": round(_python_loop(seconds), 2), "baddbmm_gflops": round(_baddbmm(seconds), 2),
            "mpe2_tag_steps_per_s": round(_mpe2_tag(seconds), 1)}
