"""The all-agent update against its matmul limit, populations of seeds, and cost against the number of agents.

Every figure is a ratio measured in the same process, interleaved, one torch thread:
- limit: the update's matmuls (every bmm/baddbmm/mm it dispatches, forward and backward, recorded with a
  dispatch mode; FLOPs = 2·m·k·n each) against (a) the issue's yardstick, plain `torch.baddbmm` + autograd
  backward of the same layers on leaf tensors, and (b) the raw aten matmul calls replayed on the same shapes
  and strides with no autograd at all. fraction = update rate / yardstick rate = achieved / yardstick GFLOP/s.
- the update runs the hand-written gradients (common/gradients.py); the same update through autograd is timed
  beside it (`handwritten_over_autograd`), and the yardstick replays the autograd formulation's layers.
- compiled: the same update with `algo.compile: true` (its functions through torch.compile, common/losses.py),
  timed in the same interleaved slices as the rest.
- population: S seeds in one stacked update against S separate learners updated in turn (seed-updates/s).
- agents: updates/s and GFLOP per update for simple_tag with 3, 6, 12 adversaries and MACCSP with 2, 4, 8 UAVs.
Also the issue's reference micro-benchmark: a stacked 84→64→64→1 critic step (8 groups) through autograd.

    python -m bench.run_all bench_update          # writes bench/results/bench_update.json and .png
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import replace
from functools import partial
from pathlib import Path

import numpy as np
import torch
from torch.utils._python_dispatch import TorchDispatchMode

from common import gradients
from common.config import AlgoConfig, EnvConfig, RunConfig
from common.envs import make_env
from common.learner import Batch, make_learner, update
from common.networks import StackedMLP
from common.population import make_population, stack_batches, update_population
from common.spec import EnvSpec

OUT = Path(__file__).resolve().parent / "results"
ALGOS = {"maddpg": AlgoConfig(name="maddpg", twin_critics=False, dueling=False, policy_delay=1),
         "ecl_mad3pg": AlgoConfig(name="ecl_mad3pg")}
MATMULS = {torch.ops.aten.bmm.default: (0, 1), torch.ops.aten.baddbmm.default: (1, 2),
           torch.ops.aten.mm.default: (0, 1), torch.ops.aten.addmm.default: (1, 2)}
AGENTS = [("simple_tag", {"num_adversaries": k, "num_good": max(1, k // 3)}, f"tag_{k}adv") for k in (3, 6, 12)] + \
         [("maccsp", {"n_uavs": k, "factored_actions": True}, f"maccsp_{k}uav") for k in (2, 4, 8)]


class MatmulRecorder(TorchDispatchMode):
    """Records every matmul the wrapped code dispatches (forward and backward) with its args' layouts."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[tuple] = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):  # noqa: ANN001 - torch's signature
        if func in MATMULS:
            meta = [(a.shape, a.stride(), a.dtype) if isinstance(a, torch.Tensor) else a for a in args]
            grads = tuple(isinstance(a, torch.Tensor) and a.requires_grad for a in args)
            self.calls.append((func, meta, dict(kwargs or {}), grads))
        return func(*args, **(kwargs or {}))


def flops(call: tuple) -> int:
    func, meta = call[:2]
    i, j = MATMULS[func]
    (a, _, _), (b, _, _) = meta[i], meta[j]
    return 2 * int(np.prod(a)) * int(b[-1])  # 2·(batch·m·k)·n


def _materialise(meta: list) -> list:
    out = []
    for m in meta:
        if isinstance(m, tuple) and len(m) == 3 and isinstance(m[2], torch.dtype):
            shape, stride, dtype = m
            size = 1 + sum((s - 1) * st for s, st in zip(shape, stride, strict=True) if s > 0)
            out.append(torch.randn(size, dtype=dtype).as_strided(shape, stride))
        else:
            out.append(m)
    return out


def replay(calls: list[tuple]) -> Callable[[], None]:
    """A function that runs exactly the recorded matmuls on fresh tensors of the same shapes and strides."""
    ops = [(func, _materialise(meta), kw) for func, meta, kw, _ in calls]

    def run() -> None:
        for func, args, kw in ops:
            func(*args, **kw)
    return run


def autograd_replay(calls: list[tuple]) -> Callable[[], None]:
    """The issue's yardstick: each forward layer of the update as a plain `torch.baddbmm` on leaf tensors,
    then one backward over them, so autograd computes the same dW / dX matmuls the update's backward does."""
    layers = []
    for func, meta, _, grads in calls:
        if func is not torch.ops.aten.baddbmm.default:
            continue  # bmm/mm calls are the backward (or einsum) matmuls the backward below re-creates
        bias, x, w = (t.detach().clone().requires_grad_(g) for t, g in zip(_materialise(meta), grads, strict=True))
        layers.append((bias, x, w))

    def run() -> None:
        outs = [torch.baddbmm(b, x, w) for b, x, w in layers]
        live = [o for o in outs if o.requires_grad]
        torch.autograd.backward(live, [torch.ones_like(o) for o in live])
        for t in (t for layer in layers for t in layer):
            t.grad = None
    return run


def batch_for(spec: EnvSpec, size: int, rng: np.random.Generator) -> Batch:
    n, o = spec.n_agents, spec.max_obs_dim
    return Batch.from_numpy({
        "obs": rng.normal(size=(size, n, o)).astype(np.float32),
        "act": np.stack([rng.integers(0, k, (size, n)) for k in spec.action_fields], -1),
        "rew": rng.normal(size=(size, n)).astype(np.float32),
        "next_obs": rng.normal(size=(size, n, o)).astype(np.float32), "terminated": np.zeros((size, n), bool)})


def per_second(fn: Callable[[], None], seconds: float) -> float:
    fn()
    count, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        fn()
        count += 1
    return count / (time.perf_counter() - t0)


def interleaved(fns: dict[str, Callable[[], None]], seconds: float, rounds: int = 3) -> dict[str, float]:
    """Calls per second of each fn, measured in alternating slices; the median slice of each."""
    rates: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(rounds):
        for k, fn in fns.items():
            rates[k].append(per_second(fn, seconds / rounds))
    return {k: float(np.median(v)) for k, v in rates.items()}


def update_flops(spec: EnvSpec, cfg: AlgoConfig, batch: Batch, manual: bool = True) -> tuple[float, list[tuple]]:
    """Matmul FLOPs per update (mean over one policy_delay cycle) and the recorded calls of that cycle, with the
    hand-written gradients (what the update runs) or through autograd (the yardstick's layers and flags)."""
    state = make_learner(spec, cfg, 0)
    gradients.set_enabled(manual)
    try:
        with MatmulRecorder() as rec:
            for _ in range(cfg.policy_delay):
                update(state, batch)
    finally:
        gradients.set_enabled(True)
    return sum(flops(c) for c in rec.calls) / cfg.policy_delay, rec.calls


def _autograd_update(state, batch: Batch) -> None:
    gradients.set_enabled(False)
    try:
        update(state, batch)
    finally:
        gradients.set_enabled(True)


def compiled_learner(spec: EnvSpec, cfg: AlgoConfig, batches: list[Batch]):  # noqa: ANN201 - (LearnerState, s)
    """A learner with `algo.compile: true` whose every compiled function is built (and run once) on `batches`
    before any timing; returns it and the build's wall seconds."""
    comp = make_learner(spec, replace(cfg, compile=True), 0)
    t0 = time.perf_counter()
    for k in range(2 * cfg.policy_delay):  # a critic step and an actor step at least
        update(comp, batches[k % len(batches)])
    return comp, time.perf_counter() - t0


def limit_row(spec: EnvSpec, cfg: AlgoConfig, size: int, seconds: float, compiled: bool) -> dict:
    """The update (hand-written gradients) against the yardstick: every forward layer of the autograd
    formulation as a plain baddbmm with autograd's backward. GFLOP/s are each side's own matmul work: the
    hand-written backward skips some (the critic trunk's dX in the dueling actor loss), so the update's
    fraction of the yardstick's GFLOP/s is below its rate ratio (`rate_over_plain_baddbmm`). With `compiled`,
    the same update with `algo.compile: true` (built first, then timed in the same interleaved slices)."""
    batch = batch_for(spec, size, np.random.default_rng(0))
    work, calls = update_flops(spec, cfg, batch)
    work_auto, calls_auto = update_flops(spec, cfg, batch, manual=False)
    state, auto_state = make_learner(spec, cfg, 0), make_learner(spec, cfg, 0)
    fns = {"update": partial(update, state, batch), "update_autograd": partial(_autograd_update, auto_state, batch),
           "baddbmm_autograd": autograd_replay(calls_auto), "aten_matmuls": replay(calls)}
    build = 0.0
    if compiled:
        comp, build = compiled_learner(spec, cfg, [batch])
        fns["update_compiled"] = partial(update, comp, batch)
    rates = interleaved(fns, seconds)
    upd = rates["update"]
    plain = rates["baddbmm_autograd"] * cfg.policy_delay  # one replay = one policy cycle of updates
    raw = rates["aten_matmuls"] * cfg.policy_delay
    row = {"batch": size, "updates_per_s": round(upd, 1),
           "autograd_updates_per_s": round(rates["update_autograd"], 1),
           "handwritten_over_autograd": round(upd / rates["update_autograd"], 2),
           "gflop_per_update": round(work / 1e9, 5), "autograd_gflop_per_update": round(work_auto / 1e9, 5),
           "achieved_gflops": round(work * upd / 1e9, 2),
           "plain_baddbmm_backward_gflops": round(work_auto * plain / 1e9, 2),
           "fraction_of_plain_baddbmm": round(work * upd / (work_auto * plain), 3),
           "rate_over_plain_baddbmm": round(upd / plain, 3),
           "autograd_fraction_of_plain_baddbmm": round(rates["update_autograd"] / plain, 3),
           "raw_aten_matmul_gflops": round(work * raw / 1e9, 2), "fraction_of_raw_matmuls": round(upd / raw, 3),
           "matmul_calls_per_update": len(calls) / cfg.policy_delay}
    if compiled:
        c = rates["update_compiled"]
        row.update({"compiled_updates_per_s": round(c, 1), "compiled_over_eager": round(c / upd, 2),
                    "compiled_achieved_gflops": round(work * c / 1e9, 2),
                    "compiled_fraction_of_plain_baddbmm": round(work * c / (work_auto * plain), 3),
                    "compile_build_s": round(build, 1)})
    return row


def reference_microbench(size: int, seconds: float) -> dict:
    """The issue's yardstick: a stacked 84->64->64->1 critic (8 groups) forward + backward through autograd."""
    mlp = StackedMLP(8, [84, 64, 64, 1])
    x = torch.randn(8, size, 84)
    work = 3 * 2 * 8 * size * (84 * 64 + 64 * 64 + 64 * 1)  # forward + two backward matmuls per layer

    def step() -> None:
        mlp.zero_grad(set_to_none=True)
        mlp(x).sum().backward()
    return {"batch": size, "gflops": round(work * per_second(step, seconds) / 1e9, 2),
            "note": "counts dX for the first layer too, as the issue's figure does"}


def _each(states: list, batches: list[Batch]) -> None:
    for st, b in zip(states, batches, strict=True):
        update(st, b)


def population_rows(spec: EnvSpec, cfg: AlgoConfig, sizes: tuple[int, ...], seconds: float) -> list[dict]:
    rows, rng = [], np.random.default_rng(1)
    for s in sizes:
        batches = [batch_for(spec, 64, rng) for _ in range(s)]
        stacked = stack_batches(batches)
        pop = make_population(spec, [RunConfig(seed=k, algo=cfg) for k in range(s)])
        alone = [make_learner(spec, cfg, k) for k in range(s)]

        rates = interleaved({"population": partial(update_population, pop, stacked),
                             "separate": partial(_each, alone, batches)}, seconds)
        rows.append({"seeds": s, "population_updates_per_s": round(rates["population"], 1),
                     "population_seed_updates_per_s": round(s * rates["population"], 1),
                     "separate_seed_updates_per_s": round(s * rates["separate"], 1),
                     "population_over_separate": round(rates["population"] / rates["separate"], 2)})
    return rows


def agent_rows(cfg: AlgoConfig, seconds: float) -> list[dict]:
    rows = []
    for env, kwargs, label in AGENTS:
        spec = make_env(EnvConfig(env, kwargs=kwargs)).spec
        batch = batch_for(spec, 64, np.random.default_rng(2))
        work, calls = update_flops(spec, cfg, batch)
        in_dim = spec.n_agents * (spec.max_obs_dim + spec.action_dim)  # the critic's first layer reads this
        first = sum(flops(c) for c in calls if any(isinstance(m, tuple) and in_dim in tuple(m[0])[-2:]
                                                   for m in c[1])) / cfg.policy_delay
        state = make_learner(spec, cfg, 0)
        rate = per_second(partial(update, state, batch), seconds)
        rows.append({"config": label, "agents": spec.n_agents, "obs_dim": spec.max_obs_dim,
                     "action_dim": spec.action_dim, "updates_per_s": round(rate, 1),
                     "gflop_per_update": round(work / 1e9, 4), "achieved_gflops": round(work * rate / 1e9, 2),
                     "critic_first_layer_flop_share": round(first / work, 3)})
    return rows


def growth_note(rows: list[dict]) -> str:
    """Which term grows fastest with the number of agents, from the measured rows."""
    parts = []
    for prefix in ("tag", "maccsp"):
        r = [x for x in rows if x["config"].startswith(prefix)]
        exp = np.log(r[-1]["gflop_per_update"] / r[0]["gflop_per_update"]) / np.log(r[-1]["agents"] / r[0]["agents"])
        share = [x["critic_first_layer_flop_share"] for x in (r[0], r[-1])]
        parts.append(f"{prefix}: FLOPs ~ n^{exp:.1f} over n = {r[0]['agents']}..{r[-1]['agents']}, critic first "
                     f"layer {share[0]:.0%} -> {share[1]:.0%} of them")
    return ("; ".join(parts) + ". The critic's first layer grows fastest: n·C stacked critics each read every "
            "agent's observation and action, n·(obs + A) inputs, so its work is ~n²·(obs + A), and in simple_tag "
            "obs itself grows with n; actors and later layers grow ~n.")


def plot(result: dict, path: Path) -> str:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return "matplotlib not installed: PNG skipped"
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    pop = result["population"]
    a1.plot([r["seeds"] for r in pop], [r["population_seed_updates_per_s"] for r in pop], "o-", label="population")
    a1.plot([r["seeds"] for r in pop], [r["separate_seed_updates_per_s"] for r in pop], "s--", label="separate")
    a1.set(xlabel="seeds S", ylabel="seed-updates/s", title="ECL-MAD3PG, simple_tag, batch 64")
    a1.legend()
    for prefix, marker in (("tag", "o-"), ("maccsp", "s-")):
        rows = [r for r in result["agents"] if r["config"].startswith(prefix)]
        a2.plot([r["agents"] for r in rows], [r["updates_per_s"] for r in rows], marker, label=prefix)
    a2.set(xlabel="agents", ylabel="updates/s", yscale="log", title="update cost vs agents, batch 64")
    a2.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return str(path.relative_to(OUT.parent.parent))


def run(quick: bool = False) -> dict:
    torch.set_num_threads(1)
    seconds = 0.6 if quick else 3.0
    spec = make_env(EnvConfig("simple_tag")).spec
    load = os.getloadavg()[0]
    notes = [f"1-min load average at start {load:.2f} on {os.cpu_count()} CPUs: compare ratios, not absolute rates",
             "the ratio against AgileRL's learn() is bench_agilerl's (it skips, saying so, without its venv)"]
    if not torch.cuda.is_available():
        notes.append("no GPU available (torch.cuda.is_available() is False): GPU updates/s skipped")
    for n in notes:
        print(f"   {n}", flush=True)
    out: dict = {"notes": notes, "torch_threads": 1, "reference_microbench": [
        reference_microbench(b, seconds) for b in (64, 256)], "limit": {}}
    for name, cfg in ALGOS.items():
        for size in (64, 256):
            out["limit"][f"simple_tag/{name}/b{size}"] = limit_row(spec, cfg, size, seconds, compiled=not quick)
            print(f"   simple_tag/{name}/b{size}: {out['limit'][f'simple_tag/{name}/b{size}']}", flush=True)
    ecl = replace(ALGOS["ecl_mad3pg"])
    out["population"] = population_rows(spec, ecl, (1, 2, 5) if quick else (1, 2, 5, 10), seconds)
    out["agents"] = agent_rows(ecl, seconds / 2)
    out["agents_note"] = growth_note(out["agents"])
    print(f"   {out['agents_note']}", flush=True)
    out["plot"] = plot(out, OUT / "bench_update.png")
    return out


if __name__ == "__main__":
    print(json.dumps(run(), indent=1))
