"""How much of a second core one Python process can use for population training: T independent populations
stepped by T Python threads at once, against one thread, in one process.

A population (services/population_serial.py) uses the second core only through torch's intra-op threads. The
other way to use it inside one process is a second Python thread (pipelining the update against the env
step, or two half-populations); that can only help as far as the work runs without the GIL. This measures the
ceiling directly: every thread trains its own population (no shared state, no locks of ours), torch at one
intra-op thread, after every population has warmed up (and built its compiled functions) on its own.
total rate(T threads) / rate(1 thread) near 1 means the threads take turns on one core.

`--release-kernel-gil` asks what the compiled path would give if its kernels ran without the GIL. In torch
2.13 they do not: inductor wraps each generated C++ CPU kernel in a Python binding whose entry is
`kernel(args); Py_RETURN_NONE;` (torch/_inductor/codecache.py, `CppPythonBindingsCodeCache`), so a thread in a
compiled kernel holds the GIL for the whole kernel, unlike eager ATen ops, which release it. The option
rewrites that entry to parse the arguments with the GIL and run the kernel between `Py_BEGIN_ALLOW_THREADS`
and `Py_END_ALLOW_THREADS`, in this benchmark process only (kernels built under it are cached under another
key). `--switch-us` sets Python's GIL switch interval (`sys.setswitchinterval`, default 5000 us): with short
GIL-free kernels a thread that released the GIL otherwise waits a whole interval to get it back.
`--seeds 3,2` trains one population per listed size, each on its own thread: one population of 5 split over
two threads, against `--seeds 5 --threads 1`.

`--cpp-wrapper` uses torch's own GIL-free path instead: inductor's C++ wrapper
(`torch._inductor.config.cpp_wrapper`) runs a whole compiled graph as one C++ call that releases the GIL at
its entry (`py::gil_scoped_release_simple`, torch/_inductor/codegen/cpp_wrapper_cpu.py, there "to support
multiple instances inference ... in different threads"). `--pipelined` trains one population with its updates
on a second thread while the first acts and steps the envs (bench/pipelined_population.py). `--fused` runs
each whole update (losses, clip, Adam, Polyak) as one such GIL-free call (bench/fused_update.py); with it the
GIL is given up once per update instead of dozens of times, which pays only with a short `--switch-us`.
`--pipelined --learner-groups 3,2` keeps one env thread for all members and splits the updates over one learner
thread per group (3 and 2 members), so that two GIL-free fused updates can run on the two cores at once.

    python -m bench.gil_ceiling --threads 2 [--compile] [--steps 5000] [--seeds 5]    (prints one JSON line)
    python -m bench.gil_ceiling --compile --release-kernel-gil --switch-us 50 --seeds 3,2
    python -m bench.gil_ceiling --compile --cpp-wrapper --threads 1 --pipelined
    python -m bench.gil_ceiling --fused --switch-us 100 --seeds 3,2
    python -m bench.gil_ceiling --fused --switch-us 100 --threads 1 --pipelined --learner-groups 3,2
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from bench.pipelined_population import PipelinedPopulation

ROOT = Path(__file__).resolve().parents[1]
HELD_ENTRY = "kernel({}); Py_RETURN_NONE;"
FREE_ENTRY = "[](auto... a) {{ Py_BEGIN_ALLOW_THREADS kernel(a...); Py_END_ALLOW_THREADS }}({}); Py_RETURN_NONE;"
"""The arguments (the `{}`, which call the Python C API) are evaluated with the GIL held, before the lambda."""


def release_kernel_gil() -> None:
    """Make inductor's CPU kernels built from now on in this process run without the GIL (see module doc).

    Refuses, rather than guessing, when this torch's kernel entry is not the one this was written against."""
    from torch._inductor import codecache

    cache = codecache.CppPythonBindingsCodeCache
    entry = getattr(cache, "call_entry_function", None)
    if entry == FREE_ENTRY:
        return
    if entry != HELD_ENTRY:
        raise RuntimeError(f"inductor's kernel entry is {entry!r}, not {HELD_ENTRY!r}: this torch is not the one "
                           "--release-kernel-gil was written for")
    cache.call_entry_function = FREE_ENTRY


def measure(threads: int, compiled: bool, steps: int, seeds: int | list[int], warm: int = 2500,
            config: str = "configs/simple_tag/ecl_mad3pg.yaml", warmup_steps: int = 1000,
            extra: tuple[str, ...] = (), pipelined: bool = False, learner_groups: list[int] | None = None) -> dict:
    """Total member env steps/s of populations stepped concurrently, one per thread: `threads` populations of
    `seeds` members, or one population per size when `seeds` is a list (then `threads` must match it).
    `pipelined`: one population (threads == 1) whose updates run on a learner thread of its own, or on one
    thread per group of members with `learner_groups` (sizes summing to `seeds`)."""
    import functools

    import torch

    from bench.pipelined_population import PipelinedPopulation
    from bench.population_timing import build, train_steps

    sizes = [seeds] * threads if isinstance(seeds, int) else list(seeds)
    if len(sizes) != threads or min(sizes) < 1:
        raise ValueError(f"{threads} threads for population sizes {sizes}")
    if pipelined and threads != 1:
        raise ValueError("pipelined: one population (its learner thread is the second thread)")
    if learner_groups and not pipelined:
        raise ValueError("learner_groups split a pipelined population's learning: add pipelined")
    torch.set_num_threads(1)
    sets = ["env.kwargs.backend=vecmpe", f"algo.compile={'true' if compiled else 'false'}",
            "train.eval_every=100000000", "train.checkpoint_every=100000000", f"train.total_steps={4 * (warm + steps)}",
            f"explore.warmup_steps={warmup_steps}", "train.torch_threads=1", *extra]
    with tempfile.TemporaryDirectory() as d:
        cls = functools.partial(PipelinedPopulation, learner_groups=learner_groups) if pipelined else None
        pops = [build(config, sets, [t * 100 + s for s in range(size)], Path(d) / f"t{t}", cls=cls)
                for t, size in enumerate(sizes)]
        for p in pops:  # one after the other: builds and first replay fills are not timed
            train_steps(p, warm)
        if learner_groups and len(learner_groups) > 1:
            _warm_groups(pops[0])
        u0 = pops[0].thread_updates if pipelined else sum(p.pop.updates for p in pops)
        workers = [threading.Thread(target=train_steps, args=(p, steps)) for p in pops]
        t0 = time.perf_counter()
        if pipelined:
            pops[0].start()
        for w in workers:
            w.start()
        for w in workers:
            w.join()
        wall = time.perf_counter() - t0
        if pipelined:
            pops[0].stop()
        updates = (pops[0].thread_updates if pipelined else sum(p.pop.updates for p in pops)) - u0
        for p in pops:
            p.close()
    return {"threads": threads, "compiled": compiled, "seeds": sizes if len(set(sizes)) > 1 else sizes[0],
            "steps": steps, "member_steps_per_s": sum(sizes) * steps / wall, "updates": updates,
            "updates_per_s": updates / wall, "wall_s": wall, "pipelined": pipelined,
            "learner_groups": learner_groups or ([sizes[0]] if pipelined else None),
            "switch_interval_us": round(sys.getswitchinterval() * 1e6, 1)}


def _warm_groups(p: PipelinedPopulation, max_rounds: int = 400) -> None:
    """Run the split learners (untimed) until every group has taken both kinds of update (critic-only and with
    an actor step), so that their compiled builds for the groups' own shapes are not timed."""
    from bench.population_timing import train_steps

    p.start()
    try:
        for _ in range(max_rounds):
            train_steps(p, 25)
            if min(g.updates for g in p.groups) >= 2 * p.cfg.algo.policy_delay:
                return
        raise RuntimeError(f"the split learners took {[g.updates for g in p.groups]} updates in "
                           f"{25 * max_rounds} warm steps")
    finally:
        p.stop()


def main(argv: list[str] | None = None) -> int:
    from common.memory import retain_freed_memory

    retain_freed_memory()
    ap = argparse.ArgumentParser(prog="python -m bench.gil_ceiling", description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--compile", action="store_true")
    ap.add_argument("--steps", type=int, default=5000, help="timed env steps per member")
    ap.add_argument("--seeds", default="5", help="members per population, or a comma list: one population per size")
    ap.add_argument("--warm", type=int, default=2500, help="untimed env steps per member first")
    ap.add_argument("--warmup-steps", type=int, default=1000, help="explore.warmup_steps (random actions)")
    ap.add_argument("--release-kernel-gil", action="store_true", help="compiled kernels run without the GIL")
    ap.add_argument("--switch-us", type=float, default=0.0, help="sys.setswitchinterval in us (0: Python's own)")
    ap.add_argument("--cpp-wrapper", action="store_true", help="inductor's C++ wrapper: each graph one GIL-free call")
    ap.add_argument("--pipelined", action="store_true", help="one population, its updates on a second thread")
    ap.add_argument("--learner-groups", default="",
                    help="with --pipelined: one learner thread per group of members, e.g. 3,2 (default: one)")
    ap.add_argument("--fused", action="store_true",
                    help="each whole update one GIL-free compiled call (bench/fused_update.py); no --compile needed")
    a = ap.parse_args(argv)
    try:
        sizes = [int(x) for x in a.seeds.split(",")]
    except ValueError:
        ap.error(f"--seeds {a.seeds!r}: an integer or a comma list of integers")
    if a.threads < 1 or a.steps < 1 or min(sizes) < 1 or a.warm < 0 or a.switch_us < 0:
        ap.error("--threads, --steps and --seeds must be >= 1, --warm and --switch-us >= 0")
    if (a.release_kernel_gil or a.cpp_wrapper) and not a.compile:
        ap.error("--release-kernel-gil and --cpp-wrapper change compiled code only: add --compile")
    if a.fused and (a.compile or a.release_kernel_gil or a.cpp_wrapper):
        ap.error("--fused replaces the whole update: leave out --compile, --release-kernel-gil and --cpp-wrapper")
    if a.pipelined and (a.threads != 1 or len(sizes) != 1):
        ap.error("--pipelined trains one population: --threads 1 and one --seeds size")
    groups = None
    if a.learner_groups:
        try:
            groups = [int(x) for x in a.learner_groups.split(",")]
        except ValueError:
            ap.error(f"--learner-groups {a.learner_groups!r}: a comma list of integers")
        if not a.pipelined or min(groups) < 1 or sum(groups) != sizes[0]:
            ap.error(f"--learner-groups {a.learner_groups}: with --pipelined, positive sizes summing to --seeds")
    threads, seeds = (a.threads, sizes[0]) if len(sizes) == 1 else (len(sizes), sizes)
    if a.release_kernel_gil:
        release_kernel_gil()
    if a.cpp_wrapper:
        import torch._inductor.config as inductor_config

        inductor_config.cpp_wrapper = True
    if a.fused:
        from bench import fused_update

        fused_update.install()
    if a.switch_us:
        sys.setswitchinterval(a.switch_us * 1e-6)
    out = measure(threads, a.compile, a.steps, seeds, a.warm, warmup_steps=a.warmup_steps, pipelined=a.pipelined,
                  learner_groups=groups)
    out["kernels_release_gil"], out["cpp_wrapper"], out["fused"] = a.release_kernel_gil, a.cpp_wrapper, a.fused
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
