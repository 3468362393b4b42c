"""bench/gil_ceiling.py's --release-kernel-gil: compiled CPU kernels that let another Python thread run.

In torch 2.13 a thread inside an inductor CPU kernel holds the GIL for the whole kernel. The benchmark's option
rebuilds the kernels' Python entry so that the kernel itself runs without it; these tests check that it does
(a second thread runs *inside* one long kernel call), that the numbers do not change, and that a torch whose
entry looks different is refused rather than patched blindly.
"""

from __future__ import annotations

import threading
import time

import pytest
import torch

from bench import gil_ceiling

pytestmark = pytest.mark.slow


def _heavy(x: torch.Tensor) -> torch.Tensor:
    """One fused, compute-bound elementwise kernel (no reduction split): ~0.1-0.5 s on this CPU."""
    for _ in range(12):
        x = torch.sin(x) * 1.0001 + torch.cos(x) * 0.5
    return x


def _ticks_inside_one_call(fn, x: torch.Tensor) -> int:
    """How often a second Python thread ran in the interior of one call of `fn` (its first and last 20% off)."""
    stamps: list[float] = []
    stop = threading.Event()

    def count() -> None:
        while not stop.is_set():
            stamps.append(time.perf_counter())

    t = threading.Thread(target=count, daemon=True)
    t.start()
    try:
        time.sleep(0.02)
        t0 = time.perf_counter()
        fn(x)
        t1 = time.perf_counter()
    finally:
        stop.set()
        t.join(timeout=10)
    lo, hi = t0 + 0.2 * (t1 - t0), t1 - 0.2 * (t1 - t0)
    return sum(lo <= s <= hi for s in stamps)


def test_released_kernels_let_a_second_thread_run_and_compute_the_same(monkeypatch, tmp_path) -> None:
    monkeypatch.setenv("TORCHINDUCTOR_CACHE_DIR", str(tmp_path / "inductor"))
    from torch._inductor import codecache

    cache = codecache.CppPythonBindingsCodeCache
    monkeypatch.setattr(cache, "call_entry_function", cache.call_entry_function)  # restored after the test
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        x = torch.linspace(-3, 3, 3_000_000)
        held = torch.compile(_heavy, dynamic=False)
        expect = held(x)
        held_ticks = _ticks_inside_one_call(held, x)
        torch._dynamo.reset()
        gil_ceiling.release_kernel_gil()
        assert cache.call_entry_function == gil_ceiling.FREE_ENTRY
        free = torch.compile(_heavy, dynamic=False)
        torch.testing.assert_close(free(x), expect, rtol=0, atol=0)
        free_ticks = _ticks_inside_one_call(free, x)
    finally:
        torch.set_num_threads(threads)
        torch._dynamo.reset()
    assert free_ticks >= 100, f"the second thread ran {free_ticks} times inside a GIL-free kernel"
    assert held_ticks * 10 < free_ticks, f"held {held_ticks} vs released {free_ticks}: the option changed nothing"


def test_an_unknown_kernel_entry_is_refused(monkeypatch) -> None:
    from torch._inductor import codecache

    monkeypatch.setattr(codecache.CppPythonBindingsCodeCache, "call_entry_function", "other({});")
    with pytest.raises(RuntimeError, match="not the one"):
        gil_ceiling.release_kernel_gil()


def test_release_needs_compile_and_sizes_must_be_integers() -> None:
    for argv in (["--release-kernel-gil"], ["--seeds", "3,x"], ["--switch-us", "-1"]):
        with pytest.raises(SystemExit) as exc:
            gil_ceiling.main(argv)
        assert exc.value.code == 2
