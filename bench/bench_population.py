"""Population mode against separate runs, and what the paper-mpe suite at 1M steps would cost on this machine.

1. **S = 5 seeds in one process vs 5 single-seed runs sharing the same cores.** The same config (simple_tag,
   MATD3, paper pacing, vecmpe backend for both) trained as five `ecl train` processes started together and as
   one `ecl train --seeds 0,1,2,3,4` process. Rate = env steps of all five members per wall second, marginal:
   the difference between a long and a short budget, so start-up, warm-up and the first replay fill cancel.
   Eager and with `algo.compile=true` on both sides (the inductor cache warmed first, so both budgets pay the
   same cached build), 1 and 2 torch threads for the population; the variants are interleaved over 2 rounds
   and each rate is the median of its rounds (this host's speed drifts by tens of percent within minutes).
2. **Suite projection.** Every configuration of paper-mpe (4 algorithms x 2 envs, with the suite's own algo.*
   overrides, i.e. compiled, and eager as the same run's baseline) trained as a population of 5
   for the same two budgets, two configurations at a time (as `ecl experiment --parallel 2` runs them), gives a
   marginal member-steps/s per configuration; the projection is sum(5 x 1M / rate) / 2 parallel jobs, plus the
   measured cost of the evaluations the suite makes (40 evals x 10 episodes per member). Checkpoint writes are
   not included (one per 100k steps per member, each a few seconds at 300k rows).
3. **How cost grows** (in-process, one thread, paper pacing): member env steps/s and updates/s of a population
   against the number of agents (simple_tag with 3, 6, 12 adversaries; MACCSP with 2, 4, 8 UAVs; S = 1) and
   against the population size S (1, 2, 5, 10; simple_tag MATD3 on vecmpe), after a warm-up past the first
   updates; JSON and bench/results/bench_population.png.
4. **Compute floor.** The suite's updates (0.25 per env step at batch 64) times the FLOPs of one update (from
   bench_update's count) at the plain-baddbmm rate measured in the same run.
5. **The GIL's ceiling** (bench/gil_ceiling.py): two Python threads in one process, each training its own
   population, against one thread; why a one-process population reaches the second core only through torch's
   intra-op threads. Then the same with inductor's compiled kernels made to run outside the GIL (which they
   do not in torch 2.13) and with inductor's C++ wrapper (each graph one GIL-free call), one population of 5
   split into 3 + 2 members over two threads, and one population with its updates pipelined on a second thread.
6. **The best in-process arrangements against separate processes, on one clock** (bench/gil_ceiling.py for
   both sides): 5 single-seed processes started together (`--seeds 1`, compiled) against the compiled
   population of 5 on one thread, the fused population split 3 + 2 over two threads and the fused population
   pipelined with one learner thread per group of 3 + 2 members; simple_tag ECL-MAD3PG, variants interleaved
   over 3 rounds, medians. Item 1 times whole `ecl train` processes (MATD3); this times the same in-process
   window (after warm-up and builds) on every side, so the arrangements that exist only in bench/ get a direct
   ratio to the target's baseline.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BUDGET_STEPS = 1_000_000
SEEDS = 5
COMMON = ["train.eval_every=10000000", "train.checkpoint_every=10000000", "env.kwargs.backend=vecmpe",
          "train.log_every_episodes=1000"]


def _train(args: list[str], tmp: Path) -> subprocess.Popen:
    # one inductor cache per benchmark run: a compiled configuration is warmed once (`_warm`), so the short and
    # the long budget pay the same (cache-hit) build and it cancels in the marginal rate
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "TORCHINDUCTOR_CACHE_DIR": str(tmp / "inductor-cache")}
    return subprocess.Popen([sys.executable, "-m", "services.cli", "train", *args, "--no-progress"], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)


def _wait(procs: list[subprocess.Popen], timeout: float = 1800) -> None:
    for p in procs:
        try:
            _, err = p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            raise
        if p.returncode != 0:
            raise RuntimeError(f"training exited {p.returncode}: {err[-2000:]}")


def _sets(extra: list[str]) -> list[str]:
    return [a for c in extra for a in ("--set", c)]


def _separate(config: str, steps: int, tmp: Path, backend: str = "vecmpe", extra: tuple[str, ...] = ()) -> float:
    common = [c if not c.startswith("env.kwargs.backend") else f"env.kwargs.backend={backend}" for c in COMMON]
    tag = f"sep{backend}{'c' if extra else ''}{steps}_{time.monotonic_ns()}"
    t0 = time.perf_counter()
    procs = [_train(["--config", config, "--set", f"train.total_steps={steps}", "--set", f"seed={s}",
                     *_sets([*common, *extra]), "--set", f"runs_dir={tmp}", "--run-id", f"{tag}_{s}"], tmp)
             for s in range(SEEDS)]
    _wait(procs)
    return time.perf_counter() - t0


def _population_cmd(config: str, steps: int, tmp: Path, tag: str) -> list[str]:
    return ["--config", config, "--set", f"train.total_steps={steps}", *_sets(COMMON),
            "--set", f"runs_dir={tmp}", "--seeds", ",".join(str(s) for s in range(SEEDS)),
            "--run-ids", ",".join(f"{tag}{steps}_{s}" for s in range(SEEDS))]


def _population(configs: list[str], steps: int, tmp: Path, threads: int = 1,
                extra: tuple[str, ...] = ()) -> list[float]:
    """Wall seconds of each config's population, the configs trained at the same time."""
    t0 = time.perf_counter()
    tag = f"pop{threads}{'c' if extra else ''}_{time.monotonic_ns()}"
    procs = [_train([*_population_cmd(c, steps, tmp, f"{tag}_{i}_"), "--set", f"train.torch_threads={threads}",
                     *_sets(list(extra))], tmp) for i, c in enumerate(configs)]
    ends: list[float | None] = [None] * len(procs)
    while any(e is None for e in ends):  # each process's own end, whichever finishes first
        for i, p in enumerate(procs):
            if ends[i] is None and p.poll() is not None:
                ends[i] = time.perf_counter() - t0
        if time.perf_counter() - t0 > 1800:
            for p in procs:
                p.kill()
            raise TimeoutError("population benchmark run took over 30 min")
        time.sleep(0.05)
    _wait(procs)  # exit codes and stderr
    return [float(e) for e in ends if e is not None]


def suite_overrides(suite: str = "configs/experiments/paper-mpe.yaml") -> tuple[str, ...]:
    """The suite's own `algo.*` overrides (e.g. algo.compile=true): they change the update's speed, so the
    projection trains with them; its train.* cadence is accounted separately (evaluations) or excluded."""
    import yaml

    overrides = (yaml.safe_load((ROOT / suite).read_text()) or {}).get("overrides") or []
    return tuple(o for o in overrides if o.startswith("algo."))


def _warm(configs: list[str], tmp: Path, extra: tuple[str, ...]) -> None:
    """A short population of each config with `extra`, so that torch.compile's cache holds its kernels."""
    if any(e.startswith("algo.compile=true") for e in extra):
        _population(configs, 1600, tmp, extra=extra)


def _eval_seconds(config: str) -> float:
    """One member's evaluation (10 greedy episodes with Q measurement) after a short population run."""
    from bench.population_timing import build

    with tempfile.TemporaryDirectory() as d:
        p = build(config, [*COMMON, "train.total_steps=50", "train.eval_episodes=10"], range(2), Path(d))
        t0 = time.perf_counter()
        p.evaluate(0)
        dt = time.perf_counter() - t0
        p.close()
    return dt


def _floor_s(env: str, algo: str) -> tuple[float, float]:
    """(seconds one 1M-step run's updates take at the plain-baddbmm rate, that rate in GFLOP/s)."""
    import numpy as np
    import torch

    from bench.bench_update import autograd_replay, batch_for, per_second, update_flops
    from common.config import load_config
    from common.envs import env_spec

    torch.set_num_threads(1)
    cfg = load_config(ROOT / f"configs/{env}/{algo}.yaml")
    spec = env_spec(cfg.env)
    work, calls = update_flops(spec, cfg.algo, batch_for(spec, cfg.algo.batch_size, np.random.default_rng(0)))
    plain = per_second(autograd_replay(calls), 1.0) * cfg.algo.policy_delay  # updates/s at the plain rate
    updates = BUDGET_STEPS * cfg.replay.samples_per_insert / cfg.algo.batch_size
    return updates / plain, work * plain / 1e9


GROWTH_AGENTS = [("configs/simple_tag/matd3.yaml", ["env.kwargs.backend=vecmpe", f"env.kwargs.num_adversaries={k}",
                   f"env.kwargs.num_good={max(1, k // 3)}"], f"tag_{k}adv") for k in (3, 6, 12)] + \
                [("configs/maccsp/matd3.yaml", [f"env.kwargs.n_uavs={k}"], f"maccsp_{k}uav") for k in (2, 4, 8)]
GROWTH_WARM = ["explore.warmup_steps=500", "replay.min_size_to_sample=1024", "replay.capacity=20000",
               "train.eval_every=10000000", "train.checkpoint_every=10000000", "train.total_steps=100000000"]


def population_rate(config: str, sets: list[str], seeds: int, warm: int, steps: int) -> dict:
    """Member env steps/s and population updates/s over `steps` joint steps after `warm` (in this process)."""
    import torch

    from bench.population_timing import build, clock, train_steps

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as d:
        p = build(config, [*GROWTH_WARM, *sets], range(seeds), Path(d))
        train_steps(p, warm)
        t = clock(p, steps=steps)
        row = {"agents": p.spec.n_agents, "seeds": seeds, "member_env_steps_per_s": round(t.member_steps_per_s, 1),
               "updates_per_s": round(t.updates_per_s, 1),
               "member_updates_per_s": round(seeds * t.updates_per_s, 1)}
        p.close()
    return row


def growth(quick: bool) -> dict:
    warm, steps = (1100, 300) if quick else (1200, 1200)
    agents = [{"config": label, **population_rate(c, sets, 1, warm, steps)} for c, sets, label in GROWTH_AGENTS]
    seeds = [{"config": "tag_3adv", **population_rate("configs/simple_tag/matd3.yaml", ["env.kwargs.backend=vecmpe"],
                                                      s, warm, steps)} for s in (1, 2, 5, 10)]
    return {"agents": agents, "population": seeds, "note": _growth_note(agents, seeds)}


def _growth_note(agents: list[dict], seeds: list[dict]) -> str:
    import math

    parts = []
    for prefix in ("tag", "maccsp"):
        r = [x for x in agents if x["config"].startswith(prefix)]
        k = math.log(r[-1]["agents"] / r[0]["agents"])
        e_env = math.log(r[0]["member_env_steps_per_s"] / r[-1]["member_env_steps_per_s"]) / k
        e_upd = math.log(r[0]["updates_per_s"] / r[-1]["updates_per_s"]) / k
        parts.append(f"{prefix}: env steps/s fall ~n^{e_env:.1f} and updates/s ~n^{e_upd:.1f} over "
                     f"n = {r[0]['agents']}..{r[-1]['agents']} agents")
    one, ten = seeds[0], seeds[-1]
    gain = ten["member_env_steps_per_s"] / one["member_env_steps_per_s"]
    parts.append(f"population: {ten['seeds']} seeds give {gain:.1f}x the member env steps/s of one "
                 "(per-op dispatch and acting shared, matmul work not)")
    return "; ".join(parts) + ". The update is what grows fastest with agents: the critics' first layer is ~n²."


def plot_growth(g: dict, path: Path) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    for prefix, marker in (("tag", "o"), ("maccsp", "s")):
        rows = [r for r in g["agents"] if r["config"].startswith(prefix)]
        x = [r["agents"] for r in rows]
        a.loglog(x, [r["member_env_steps_per_s"] for r in rows], marker + "-", label=f"{prefix} env steps/s")
        a.loglog(x, [r["updates_per_s"] for r in rows], marker + "--", label=f"{prefix} updates/s")
    a.set_xlabel("agents")
    a.set_title("one run (S = 1), paper pacing")
    a.legend(fontsize=8)
    x = [r["seeds"] for r in g["population"]]
    b.plot(x, [r["member_env_steps_per_s"] for r in g["population"]], "o-", label="member env steps/s")
    b.plot(x, [r["member_updates_per_s"] for r in g["population"]], "s--", label="member updates/s")
    b.set_xlabel("population size S")
    b.set_title("simple_tag MATD3, vecmpe")
    b.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return str(path.relative_to(ROOT))


def population_vs_separate(short: int, long: int, rounds: int = 2) -> dict:
    """Item 1: member env steps/s of one population of 5 against 5 separate runs, eager and compiled.

    The host's speed drifts by tens of percent within minutes, so the variants are interleaved: each round runs
    every variant at both budgets, and each variant's rate is the median of its rounds' marginal rates."""
    tag = "configs/simple_tag/matd3.yaml"
    comp = ("algo.compile=true",)
    variants = {
        "separate_vecmpe": lambda n, tmp: _separate(tag, n, tmp),
        "separate_mpe2": lambda n, tmp: _separate(tag, n, tmp, "mpe2"),
        "population_1_thread": lambda n, tmp: _population([tag], n, tmp)[0],
        "population_2_threads": lambda n, tmp: _population([tag], n, tmp, 2)[0],
        "separate_vecmpe_compiled": lambda n, tmp: _separate(tag, n, tmp, extra=comp),
        "population_compiled": lambda n, tmp: _population([tag], n, tmp, extra=comp)[0],
        "population_compiled_2_threads": lambda n, tmp: _population([tag], n, tmp, 2, extra=comp)[0]}
    steps = SEEDS * (long - short)
    slices: dict[str, list[float]] = {k: [] for k in variants}
    walls: dict[str, list[dict[int, float]]] = {k: [] for k in variants}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for warm in ("population_compiled", "population_compiled_2_threads", "separate_vecmpe_compiled"):
            variants[warm](1600, tmp)  # every compiled shape and thread count in the cache before timing
        for _ in range(rounds):
            for k, fn in variants.items():
                w = {n: fn(n, tmp) for n in (short, long)}
                walls[k].append(w)
                slices[k].append(steps / (w[long] - w[short]))
    rate = {k: float(np.median(v)) for k, v in slices.items()}
    base = rate["separate_vecmpe"]
    for k, v in rate.items():
        print(f"   {k}: {v:.0f} member env steps/s = {v / base:.2f}x of {SEEDS} separate runs (vecmpe), "
              f"{v / rate['separate_mpe2']:.2f}x of {SEEDS} separate runs (mpe2) on {os.cpu_count()} cores "
              f"(rounds: {', '.join(f'{x:.0f}' for x in slices[k])})", flush=True)
    return {
        "config": tag, "rounds": rounds, "member_steps_per_s": {k: round(v, 1) for k, v in rate.items()},
        "member_steps_per_s_rounds": {k: [round(x, 1) for x in v] for k, v in slices.items()},
        "ratio_vs_separate_vecmpe": {k: round(v / base, 2) for k, v in rate.items()},
        "ratio_vs_separate_mpe2": {k: round(v / rate["separate_mpe2"], 2) for k, v in rate.items()},
        "compiled_population_over_compiled_separate": round(rate["population_compiled"]
                                                            / rate["separate_vecmpe_compiled"], 2),
        "compiled_population_2_threads_over_compiled_separate": round(rate["population_compiled_2_threads"]
                                                                      / rate["separate_vecmpe_compiled"], 2),
        "target_ratio": 2.0, "wall_s": walls,
        "note": "like with like: population_1_thread / separate_vecmpe (both eager, vecmpe) and population_compiled "
                "/ separate_vecmpe_compiled (both algo.compile=true, inductor cache warmed beforehand for every "
                "compiled shape and thread count); median over interleaved rounds"}


RELEASED_SWITCH_US = 50
FUSED_SWITCH_US = 100
"""GIL switch interval for the GIL-free-kernel rows: at Python's 5 ms a thread that released the GIL for a
short kernel waits an interval to get it back (measured: 200 us and the default are slower than 50 us)."""


def _gil_cmd(threads: int, seeds: str, steps: int, warm: int, extra: list[str]) -> list[str]:
    return [sys.executable, "-m", "bench.gil_ceiling", "--threads", str(threads), "--steps", str(steps),
            "--seeds", seeds, "--warm", str(warm), *extra]


def _gil_run(env: dict, threads: int, seeds: str, steps: int, warm: int, extra: list[str]) -> dict:
    """The JSON line of one `python -m bench.gil_ceiling` process (its own interpreter: the GIL options, the
    kernel entry it patches and inductor's wrapper mode are process-wide)."""
    cmd = _gil_cmd(threads, seeds, steps, warm, extra)
    res = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=1800)
    if res.returncode != 0:
        raise RuntimeError(f"gil_ceiling exited {res.returncode}: {res.stderr[-2000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def _gil_rate(env: dict, threads: int, seeds: str, steps: int, warm: int, extra: list[str]) -> float:
    """Member steps/s of one `python -m bench.gil_ceiling` process."""
    return float(_gil_run(env, threads, seeds, steps, warm, extra)["member_steps_per_s"])


GIL_FREE_VARIANTS = {
    "compiled_kernels_release_gil": ["--compile", "--release-kernel-gil", "--switch-us", str(RELEASED_SWITCH_US)],
    "compiled_cpp_wrapper": ["--compile", "--cpp-wrapper"],
    "fused_update": ["--fused", "--switch-us", str(FUSED_SWITCH_US)],
}
"""The ways compiled code can leave the GIL: each inductor kernel released by our patch, each loss graph run by
inductor's C++ wrapper, which releases the GIL itself, or the whole update (losses, clip, Adam, Polyak) as one
such call (bench/fused_update.py), with a short switch interval so that a thread back from it waits less."""
PIPELINED = ("compiled_cpp_wrapper", "fused_update")
SPLIT_LEARNERS = ("fused_update",)
"""Pipelined with one learner thread per group of members (3 + 2): two GIL-free fused updates at once beside the
env thread; only the fused update gives up the GIL for a whole update, so only it is tried."""


def gil_ceiling(steps: int, seeds: int = SEEDS, warm: int = 2500) -> dict:
    """Item 5: two Python threads in one process, each training its own population, against one thread
    (bench/gil_ceiling.py), eager and compiled: how much of the second core a one-process design can reach.
    Then, for each GIL-free variant: the same, one population of 5 split 3 + 2 over two threads, and (C++
    wrapper) one population of 5 with its updates pipelined on a second thread."""
    out: dict = {}
    with tempfile.TemporaryDirectory() as d:
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "TORCHINDUCTOR_CACHE_DIR": str(Path(d) / "inductor-cache")}
        for compiled in (False, True):
            mode = "compiled" if compiled else "eager"
            rates = {}
            for threads in (1, 2):
                rates[threads] = _gil_rate(env, threads, str(seeds), steps, warm,
                                           ["--compile"] if compiled else [])
            out[mode] = {"one_thread": round(rates[1], 1), "two_threads": round(rates[2], 1),
                         "two_over_one": round(rates[2] / rates[1], 2)}
            print(f"   one process, two Python threads ({mode}): {rates[2]:.0f} vs {rates[1]:.0f} member steps/s with "
                  f"one = {rates[2] / rates[1]:.2f}x", flush=True)
        held = out["compiled"]["one_thread"]
        split = f"{seeds - seeds // 2},{seeds // 2}"
        for variant, flags in GIL_FREE_VARIANTS.items():
            rows = {}
            for name, threads, sizes in (("one_thread", 1, str(seeds)), ("two_threads", 2, str(seeds)),
                                         ("split_3_2", 1, split)):
                rows[name] = round(_gil_rate(env, threads, sizes, steps, warm, flags), 1)
            out[variant] = {**rows, "two_over_one": round(rows["two_threads"] / rows["one_thread"], 2),
                            "split_over_held_population": round(rows["split_3_2"] / held, 2),
                            "one_thread_over_held": round(rows["one_thread"] / held, 2)}
            if variant in PIPELINED:
                serial = _gil_run(env, 1, str(seeds), steps, warm, flags)
                piped = _gil_run(env, 1, str(seeds), steps, warm, [*flags, "--pipelined"])
                out[variant]["pipelined"] = {
                    "serial_member_steps_per_s": round(serial["member_steps_per_s"], 1),
                    "pipelined_member_steps_per_s": round(piped["member_steps_per_s"], 1),
                    "serial_updates_per_s": round(serial["updates_per_s"], 1),
                    "pipelined_updates_per_s": round(piped["updates_per_s"], 1),
                    "steps_ratio": round(piped["member_steps_per_s"] / serial["member_steps_per_s"], 2),
                    "updates_ratio": round(piped["updates_per_s"] / serial["updates_per_s"], 2)}
            if variant in SPLIT_LEARNERS:
                groups = _gil_run(env, 1, str(seeds), steps, warm, [*flags, "--pipelined", "--learner-groups", split])
                out[variant]["pipelined"].update({
                    "split_learners": split,
                    "split_learners_member_steps_per_s": round(groups["member_steps_per_s"], 1),
                    "split_learners_updates_per_s": round(groups["updates_per_s"], 1),
                    "split_learners_steps_ratio": round(groups["member_steps_per_s"] / serial["member_steps_per_s"], 2),
                    "split_learners_over_held_population": round(groups["member_steps_per_s"] / held, 2)})
            print(f"   {variant}: two threads {rows['two_threads']:.0f} vs one {rows['one_thread']:.0f} member "
                  f"steps/s; one population of {seeds} split {split} over two threads {rows['split_3_2']:.0f} vs "
                  f"{held:.0f} for the population on one thread", flush=True)
        for variant in PIPELINED:
            pipe = out[variant]["pipelined"]
            print(f"   pipelined ({variant}): {pipe['steps_ratio']:.2f}x the env steps/s and "
                  f"{pipe['updates_ratio']:.2f}x the updates/s of the same population on one thread", flush=True)
            if "split_learners" in pipe:
                print(f"   pipelined, learners split {pipe['split_learners']} ({variant}): "
                      f"{pipe['split_learners_steps_ratio']:.2f}x the env steps/s of the same population on one "
                      f"thread, {pipe['split_learners_over_held_population']:.2f}x the compiled population's",
                      flush=True)
    out["compiled_kernels_release_gil"]["switch_interval_us"] = RELEASED_SWITCH_US
    out["fused_update"]["switch_interval_us"] = FUSED_SWITCH_US
    out["note"] = ("each thread trains its own population of simple_tag ECL-MAD3PG (vecmpe), torch at 1 intra-op "
                   "thread; near 1x means the GIL lets the threads take turns on one core. "
                   "compiled_kernels_release_gil: the same with inductor's CPU kernels run outside the GIL "
                   "(bench/gil_ceiling.py --release-kernel-gil); compiled_cpp_wrapper: with inductor's C++ wrapper, "
                   "which runs each compiled graph as one GIL-free call; fused_update: each whole update as one such "
                   "call (bench/fused_update.py) at a 100 us switch interval; split_3_2: one population of 5 split "
                   "into 3 + 2 members on two threads, against the compiled population of 5 on one thread; pipelined: "
                   "one population of 5, updates on a second thread (bench/pipelined_population.py), its acting "
                   "lagging by up to the rate limiter's window, so updates/s is the fair figure; split_learners: "
                   "pipelined with one learner thread per group of members (3 + 2), each group's update one fused "
                   "GIL-free call, one env thread for all 5")
    return out


def _gil_separate(env: dict, steps: int, warm: int, seeds: int = SEEDS) -> dict:
    """`seeds` single-seed `bench.gil_ceiling --seeds 1 --compile` processes started together: their summed
    member steps/s (each times its own window after its warm-up; they start together and do the same work)."""
    cmd = _gil_cmd(1, "1", steps, warm, ["--compile"])
    outs = []
    with tempfile.TemporaryDirectory() as d:  # stderr to files: a full pipe must not stall a process not yet read
        errs = [open(Path(d) / f"err{k}", "w+") for k in range(seeds)]  # noqa: SIM115 - closed below
        procs = [subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=err, text=True)
                 for err in errs]
        try:
            for proc, err in zip(procs, errs, strict=True):
                out, _ = proc.communicate(timeout=1800)
                if proc.returncode != 0:
                    err.seek(0)
                    raise RuntimeError(f"gil_ceiling exited {proc.returncode}: {err.read()[-2000:]}")
                outs.append(json.loads(out.strip().splitlines()[-1]))
        finally:
            for proc, err in zip(procs, errs, strict=True):
                if proc.poll() is None:
                    proc.kill()
                    proc.wait(10)
                err.close()
    each = [round(o["member_steps_per_s"], 1) for o in outs]
    return {"member_steps_per_s": round(sum(each), 1), "each": each}


IN_PROCESS_BEST = {
    "population_compiled": ("5", ["--compile"]),
    "fused_split_3_2": ("3,2", ["--fused", "--switch-us", str(FUSED_SWITCH_US)]),
    "fused_pipelined_split_learners_3_2": ("5", ["--fused", "--switch-us", str(FUSED_SWITCH_US), "--pipelined",
                                                 "--learner-groups", "3,2"]),
}
"""Item 6's in-process rows: (seeds argument, flags) of `bench.gil_ceiling`."""


def in_process_vs_separate(steps: int, warm: int = 2500, rounds: int = 3) -> dict:
    """Item 6: member env steps/s of the best one-process arrangements and of 5 single-seed processes, all
    timed by bench/gil_ceiling.py, interleaved over `rounds`; medians and ratios to the separate processes."""
    names = ["separate_5_processes_compiled", *IN_PROCESS_BEST]
    per_round: dict[str, list[float]] = {k: [] for k in names}
    with tempfile.TemporaryDirectory() as d:
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "TORCHINDUCTOR_CACHE_DIR": str(Path(d) / "inductor-cache")}
        _gil_separate(env, max(steps // 5, 200), min(warm, 1500))  # the single-seed shapes into the cache first
        for _ in range(rounds):
            per_round["separate_5_processes_compiled"].append(_gil_separate(env, steps, warm)["member_steps_per_s"])
            for name, (seeds, flags) in IN_PROCESS_BEST.items():
                threads = len(seeds.split(","))
                per_round[name].append(round(_gil_rate(env, threads, seeds, steps, warm, flags), 1))
    rate = {k: float(np.median(v)) for k, v in per_round.items()}
    base = rate["separate_5_processes_compiled"]
    for k, v in rate.items():
        print(f"   {k}: {v:.0f} member env steps/s = {v / base:.2f}x of {SEEDS} single-seed processes "
              f"(rounds: {', '.join(f'{x:.0f}' for x in per_round[k])})", flush=True)
    return {"config": "configs/simple_tag/ecl_mad3pg.yaml", "rounds": rounds, "steps": steps, "warm": warm,
            "member_steps_per_s": {k: round(v, 1) for k, v in rate.items()},
            "member_steps_per_s_rounds": per_round,
            "ratio_vs_separate": {k: round(v / base, 2) for k, v in rate.items()}, "target_ratio": 2.0,
            "note": "every side timed by bench/gil_ceiling.py after its own warm-up and builds, torch at one "
                    "intra-op thread; separate: 5 single-seed populations (--seeds 1, compiled) in 5 processes "
                    "started together; medians over interleaved rounds"}


def per_core(pvs: dict, cores: int) -> dict:
    """The population's rate against what each core gives the separate runs (they use all `cores`; a population
    uses one, plus torch's intra-op threads when it has two)."""
    r = pvs["member_steps_per_s"]
    return {"eager": round(r["population_1_thread"] / (r["separate_vecmpe"] / cores), 2),
            "compiled": round(r["population_compiled"] / (r["separate_vecmpe_compiled"] / cores), 2),
            "note": f"population at 1 thread / (5 separate runs' rate / {cores} cores), like with like"}


def run(quick: bool = False) -> dict:
    short, long = (1500, 3500) if quick else (3000, 9000)
    out: dict = {"seeds": SEEDS, "budgets": [short, long], "cores": os.cpu_count()}
    out["population_vs_separate"] = population_vs_separate(short, long, 1 if quick else 2)
    out["population_vs_separate"]["per_core"] = per_core(out["population_vs_separate"], os.cpu_count() or 1)
    out["gil_ceiling"] = gil_ceiling(1000 if quick else 5000)
    out["in_process_vs_separate"] = in_process_vs_separate(1000 if quick else 5000, rounds=1 if quick else 3)
    g = growth(quick)
    g["plot"] = plot_growth(g, ROOT / "bench/results/bench_population.png")
    out["growth"] = g
    print(f"   growth: {g['note']}", flush=True)
    if quick:
        return out
    configs = [(e, a) for e in ("simple_tag", "simple_adversary") for a in ("maddpg", "matd3", "permad3", "ecl_mad3pg")]
    extra = suite_overrides()
    modes = {"suite": extra, "eager": ()} if extra else {"suite": extra}  # eager: the same run's baseline
    rates: dict[str, dict[str, float]] = {m: {} for m in modes}
    evals, floors = {}, {}
    for i in range(0, len(configs), 2):
        pair = configs[i:i + 2]
        paths = [f"configs/{e}/{a}.yaml" for e, a in pair]
        with tempfile.TemporaryDirectory() as d:
            _warm(paths, Path(d), extra)
            for mode, sets in modes.items():
                walls = {n: _population(paths, n, Path(d), extra=sets) for n in (short, long)}
                for j, (e, a) in enumerate(pair):
                    rates[mode][f"{e}/{a}"] = SEEDS * (long - short) / (walls[long][j] - walls[short][j])
    for e, a in configs:
        evals[f"{e}/{a}"] = _eval_seconds(f"configs/{e}/{a}.yaml")
        floors[f"{e}/{a}"], _ = _floor_s(e, a)
    eval_s = sum(SEEDS * 40 * t for t in evals.values())
    projection = {m: (sum(SEEDS * BUDGET_STEPS / v for v in r.values()) + eval_s) / 2 / 3600
                  for m, r in rates.items()}
    projection_h = projection["suite"]
    floor_h = sum(SEEDS * f for f in floors.values()) / 2 / 3600
    out["suite"] = {
        "suite": "paper-mpe", "steps_per_run": BUDGET_STEPS, "seeds": SEEDS, "configurations": len(configs),
        "suite_algo_overrides": list(extra),
        "member_steps_per_s": {k: round(v, 1) for k, v in rates["suite"].items()},
        "eval_s_per_member_eval": {k: round(v, 2) for k, v in evals.items()},
        "projection_h_at_parallel_2": round(projection_h, 2), "target_h": 4.0,
        "compute_floor_h_at_parallel_2": round(floor_h, 2),
        "note": "checkpoint writes and torch.compile's one-off build per job (~20-60 s) excluded; rates measured "
                "two populations at a time on this machine, with the suite's algo.* overrides"}
    if "eager" in rates:
        out["suite"].update({
            "eager_member_steps_per_s": {k: round(v, 1) for k, v in rates["eager"].items()},
            "eager_projection_h_at_parallel_2": round(projection["eager"], 2),
            "suite_over_eager": {k: round(rates["suite"][k] / v, 2) for k, v in rates["eager"].items()}})
    print(f"   paper-mpe at 1M steps x {SEEDS} seeds x 8 configurations: projected {projection_h:.2f} h at "
          f"--parallel 2 (target 4 h) with {list(extra)}"
          + (f", {projection['eager']:.2f} h eager in the same run" if "eager" in projection else "")
          + f"; compute floor {floor_h:.2f} h", flush=True)
    for k, v in rates["suite"].items():
        print(f"     {k}: {v:.0f} member env steps/s, eval {evals[k]:.2f} s", flush=True)
    return out
