"""Which ways of running a compiled graph let a second Python thread use the other core (the GIL question).

A population can reach the second core from one process only if its kernels run while another thread runs
Python. This benchmark runs one small graph with the update's shapes (a stacked 84→64 layer and four 64→64
layers with ReLU over 40 groups × batch 64: 5 seeds × 4 agents × 2 critics) four ways: eager ATen ops,
`torch.compile` (inductor's default Python wrapper), `torch.compile` with inductor's C++ wrapper, and an
AOTInductor package (`torch._inductor.aoti_compile_and_package`, called through its loader). For each it times
the graph alone, a pure-Python counting loop alone, and the two on two threads at once. With the GIL released
for the whole call the two fractions add up to ~2 (two cores); with it held, or taken back often, to ~1.

    python -m bench.run_all bench_gil_release

Measured 2026-12-19 (torch 2.13.0, CPython 3.11, 2 cores) with the same method on the whole fused update
(bench/fused_update.py, S = 5 simple_tag MATD3: every loss, gradient, clip, Adam and Polyak step in one graph):
as one AOTInductor call it kept 0.45 of its speed and left the Python thread 0.35 (the call holds the GIL);
through `torch.compile` + C++ wrapper the Python thread kept its full speed but the update only 0.05 at the
default 5 ms switch interval (its runtime wrapper retakes the GIL for the guards and the input-mutation copies,
each time waiting for the interval) and 0.53 at 100 us. docs/architecture.md ("Population speed") has the reading.
"""

from __future__ import annotations

import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

VARIANTS = ("eager", "compile", "compile_cpp_wrapper", "compile_cpp_wrapper_switch_100us", "aoti")
SHORT_SWITCH, SHORT_SWITCH_S = "_switch_100us", 1e-4
"""A variant name ending in SHORT_SWITCH runs with Python's GIL switch interval at 100 us (default 5 ms)."""
GROUPS, BATCH, IN, HIDDEN, LAYERS = 40, 64, 84, 64, 4


def _graph() -> tuple[Callable, tuple]:
    import torch

    class Stack(torch.nn.Module):
        def forward(self, x, w_in, b_in, w, b):
            h = torch.relu(torch.baddbmm(b_in, x, w_in))
            for j in range(LAYERS):
                h = torch.relu(torch.baddbmm(b[j], h, w[j]))
            return h.sum(), h

    g = torch.Generator().manual_seed(0)
    args = (torch.randn(GROUPS, BATCH, IN, generator=g), torch.randn(GROUPS, IN, HIDDEN, generator=g) * 0.1,
            torch.randn(GROUPS, 1, HIDDEN, generator=g), torch.randn(LAYERS, GROUPS, HIDDEN, HIDDEN, generator=g) * 0.1,
            torch.randn(LAYERS, GROUPS, 1, HIDDEN, generator=g))
    return Stack(), args


def build(variant: str, tmp: Path) -> tuple[Callable, tuple]:
    """The graph as `variant` runs it, and its arguments (one warm call made)."""
    import torch

    module, args = _graph()
    variant = variant.removesuffix(SHORT_SWITCH)
    if variant == "eager":
        fn = module
    elif variant == "compile":
        fn = torch.compile(module, dynamic=False, fullgraph=True)
    elif variant == "compile_cpp_wrapper":
        fn = torch.compile(module, dynamic=False, fullgraph=True, options={"cpp_wrapper": True})
    elif variant == "aoti":
        program = torch.export.export(module, args, strict=False)
        fn = torch._inductor.aoti_load_package(
            torch._inductor.aoti_compile_and_package(program, package_path=str(tmp / "stack.pt2")))
    else:
        raise ValueError(f"variant {variant!r}: one of {', '.join(VARIANTS)} (any with {SHORT_SWITCH})")
    fn(*args)
    return fn, args


def _rates(jobs: dict[str, Callable[[], None]], seconds: float) -> dict[str, float]:
    """Each job's calls/s, all jobs running at once on their own threads for `seconds`."""
    end = time.perf_counter() + seconds
    out: dict[str, float] = {}

    def loop(name: str, job: Callable[[], None]) -> None:
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() < end:
            job()
            n += 1
        out[name] = n / (time.perf_counter() - t0)

    threads = [threading.Thread(target=loop, args=item) for item in jobs.items()]
    for t in threads:
        t.start()
    for t in threads:
        t.join(seconds + 60)
    return out


def python_work() -> None:
    """A slice of pure-Python work that holds the GIL throughout (a stand-in for the env step's Python)."""
    total = 0
    for i in range(2000):
        total += i


def measure(variant: str, seconds: float, tmp: Path) -> dict:
    """`variant`'s rates; one ending in `_switch_100us` with Python's GIL switch interval at 100 us (default 5 ms),
    so a thread that wants the GIL back waits less for the other to drop it (restored afterwards)."""
    import sys

    import torch

    torch.set_num_threads(1)
    fn, args = build(variant, tmp)
    previous = sys.getswitchinterval()
    if variant.endswith(SHORT_SWITCH):
        sys.setswitchinterval(SHORT_SWITCH_S)
    try:
        return _measure(fn, args, seconds)
    finally:
        sys.setswitchinterval(previous)


def _measure(fn: Callable, args: tuple, seconds: float) -> dict:

    def call() -> None:
        fn(*args)

    alone = _rates({"graph": call}, seconds)["graph"]
    python = _rates({"python": python_work}, seconds)["python"]
    both = _rates({"graph": call, "python": python_work}, seconds)
    graph_frac, python_frac = both["graph"] / alone, both["python"] / python
    return {"graph_calls_per_s": round(alone, 1), "graph_beside_python": round(graph_frac, 2),
            "python_beside_graph": round(python_frac, 2), "cores_used": round(graph_frac + python_frac, 2)}


def run(quick: bool = False, variants: tuple[str, ...] = VARIANTS, seconds: float | None = None) -> dict:
    secs = seconds if seconds is not None else (1.0 if quick else 4.0)
    out: dict = {}
    with tempfile.TemporaryDirectory(prefix="bench-gil-") as tmp:
        for v in variants:
            out[v] = measure(v, secs, Path(tmp))
            print(f"   {v}: {out[v]}", flush=True)
    out["shapes"] = {"groups": GROUPS, "batch": BATCH, "in": IN, "hidden": HIDDEN, "layers": LAYERS + 1}
    out["note"] = ("cores_used = the graph's fraction of its speed alone + the Python loop's, both running on two "
                   "threads at once: ~2 when the call runs without the GIL, ~1 when it holds it or takes it back "
                   "often; torch 2.13's AOTInductor loader holds it for the whole call")
    return out
