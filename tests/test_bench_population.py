"""bench_population's suite projection trains with the suite's own algo.* overrides (e.g. algo.compile)."""

from __future__ import annotations

import threading
from pathlib import Path

import yaml

from bench.bench_population import suite_overrides

ROOT = Path(__file__).resolve().parents[1]


def test_the_projection_takes_the_suites_algo_overrides_and_no_cadence(tmp_path: Path) -> None:
    suite = tmp_path / "s.yaml"
    suite.write_text(yaml.safe_dump({"overrides": ["train.eval_every=10", "algo.compile=true", "algo.tau=0.02",
                                                   "env.kwargs.backend=vecmpe"]}))
    assert suite_overrides(str(suite)) == ("algo.compile=true", "algo.tau=0.02")
    assert "algo.compile=true" in suite_overrides()  # paper-mpe itself trains compiled


def test_a_suite_without_overrides_projects_eager(tmp_path: Path) -> None:
    suite = tmp_path / "s.yaml"
    suite.write_text(yaml.safe_dump({"name": "x"}))
    assert suite_overrides(str(suite)) == ()


def test_per_core_ratio_divides_the_separate_runs_rate_by_the_cores() -> None:
    from bench.bench_population import per_core

    pvs = {"member_steps_per_s": {"population_1_thread": 1500.0, "separate_vecmpe": 1000.0,
                                  "population_compiled": 1800.0, "separate_vecmpe_compiled": 1600.0}}
    out = per_core(pvs, 2)
    assert (out["eager"], out["compiled"]) == (3.0, 2.25)


def test_gil_ceiling_trains_one_population_per_thread(tmp_path: Path) -> None:
    """Both threads' populations train (updates happen) for the timed steps; a small, bounded run."""
    from bench.gil_ceiling import measure

    out = measure(threads=2, compiled=False, steps=120, seeds=2, warm=200, warmup_steps=100,
                  extra=("replay.min_size_to_sample=128",))
    assert out["threads"] == 2 and out["member_steps_per_s"] > 0
    assert out["updates"] > 0


def test_a_pipelined_population_trains_on_its_learner_thread(tmp_path: Path) -> None:
    """bench/pipelined_population.py: the learner thread updates while the main thread steps, the rate limiter
    still paces it (updates happen, the join is bounded), and the thread is gone after stop()."""
    from bench.gil_ceiling import measure

    out = measure(threads=1, compiled=False, steps=300, seeds=2, warm=200, warmup_steps=100, pipelined=True,
                  extra=("replay.min_size_to_sample=128",))
    assert out["pipelined"] and out["updates"] > 0 and out["member_steps_per_s"] > 0
    assert not any(t.name == "population-learner" for t in threading.enumerate())


def test_split_learners_each_update_their_own_members(tmp_path: Path) -> None:
    """--learner-groups: one env thread for all members, one learner thread per group. Each group updates (its
    own count), the acting copy holds each group's current actor in that group's seed slices, the members'
    tables still pace it, and every learner thread is gone after stop()."""
    import functools

    import torch

    from bench.gil_ceiling import _warm_groups
    from bench.pipelined_population import PipelinedPopulation
    from bench.population_timing import build, train_steps

    sets = ["env.kwargs.backend=vecmpe", "train.eval_every=100000000", "train.checkpoint_every=100000000",
            "train.total_steps=100000", "explore.warmup_steps=100", "train.torch_threads=1",
            "replay.min_size_to_sample=128"]
    p = build("configs/simple_tag/ecl_mad3pg.yaml", sets, [0, 1, 2], tmp_path,
              cls=functools.partial(PipelinedPopulation, learner_groups=[2, 1]))
    try:
        train_steps(p, 200)
        _warm_groups(p)  # starts, steps until both groups took both kinds of update, stops
        assert [g.hi - g.lo for g in p.groups] == [2, 1]
        assert min(g.updates for g in p.groups) >= 2 * p.cfg.algo.policy_delay
        outer, seeds = p.acting_actor.seed_layout
        for g in p.groups:
            for mine, theirs in zip(p.acting_actor.parameters(), g.state.actor.parameters(), strict=True):
                assert torch.equal(mine.view(outer, seeds, -1)[:, g.lo:g.hi], theirs.view(outer, g.hi - g.lo, -1))
        assert not any(t.name == "population-learner" for t in threading.enumerate())
        for t in p.tables:  # the pacing held: every member's samples stayed inside its limiter's window
            lim = t.rate_limiter
            assert lim.samples > 0 and lim.diff >= lim.min_diff
    finally:
        p.close()


def test_split_learner_sizes_must_cover_the_population(tmp_path: Path) -> None:
    import pytest

    from bench.gil_ceiling import main
    from bench.pipelined_population import PipelinedPopulation
    from common.config import load_config

    with pytest.raises(SystemExit):
        main(["--threads", "1", "--pipelined", "--seeds", "5", "--learner-groups", "3,3"])
    with pytest.raises(SystemExit):
        main(["--seeds", "5", "--learner-groups", "3,2"])  # not pipelined
    cfgs = [load_config(ROOT / "configs/simple_tag/ecl_mad3pg.yaml", [f"seed={s}"]) for s in (0, 1)]
    with pytest.raises(ValueError, match="summing to the population's 2"):
        PipelinedPopulation(cfgs, [tmp_path / "a", tmp_path / "b"], learner_groups=[1, 2])


def test_gil_ceiling_refuses_a_zero_thread_count() -> None:
    import pytest

    from bench.gil_ceiling import main

    with pytest.raises(SystemExit) as exc:
        main(["--threads", "0"])
    assert exc.value.code == 2


def test_gil_ceiling_refuses_the_fused_update_with_compile_flags() -> None:
    import pytest
    import torch._inductor.config as inductor_config

    from bench.gil_ceiling import main

    for flags in (["--fused", "--compile"], ["--fused", "--compile", "--cpp-wrapper"]):
        with pytest.raises(SystemExit) as exc:
            main(flags)
        assert exc.value.code == 2
    assert not inductor_config.cpp_wrapper  # refused before any process-wide setting is made


def test_the_quick_run_reports_per_core_and_gil_sections(monkeypatch, tmp_path: Path) -> None:
    """run()'s wiring: the measured sections (stubbed here, each measured by its own tests) land in the output."""
    import bench.bench_population as bp

    rates = {"population_1_thread": 1500.0, "separate_vecmpe": 1000.0, "population_compiled": 1800.0,
             "separate_vecmpe_compiled": 1600.0}
    monkeypatch.setattr(bp, "population_vs_separate", lambda short, long, rounds: {"member_steps_per_s": rates})
    monkeypatch.setattr(bp, "growth", lambda quick: {"note": "stub"})
    monkeypatch.setattr(bp, "plot_growth", lambda g, path: str(tmp_path / "plot.png"))
    monkeypatch.setattr(bp, "gil_ceiling", lambda steps: {"steps": steps})
    out = bp.run(quick=True)
    assert out["population_vs_separate"]["per_core"]["eager"] == round(1500 / (1000 / out["cores"]), 2)
    assert out["gil_ceiling"] == {"steps": 1000}


def test_the_gil_ceiling_section_measures_released_kernels_against_the_held_population(monkeypatch) -> None:
    """gil_ceiling()'s commands and arithmetic, with each bench.gil_ceiling process answered by a stub (the
    process itself is measured by tests/test_kernel_gil.py and the bounded run above)."""
    import json
    import subprocess

    import bench.bench_population as bp

    calls: list[list[str]] = []
    rates = {("eager", "1"): 100.0, ("eager", "2"): 130.0, ("held", "1"): 200.0, ("held", "2"): 240.0,
             ("free", "1"): 210.0, ("free", "2"): 330.0, ("free", "split"): 220.0,
             ("wrapper", "1"): 200.0, ("wrapper", "2"): 300.0, ("wrapper", "split"): 180.0,
             ("wrapper", "piped"): 250.0, ("fused", "1"): 180.0, ("fused", "2"): 300.0, ("fused", "split"): 200.0,
             ("fused", "piped"): 216.0, ("fused", "groups"): 144.0}

    def fake_run(cmd, **kwargs):
        calls.append(cmd)
        mode = ("free" if "--release-kernel-gil" in cmd else "wrapper" if "--cpp-wrapper" in cmd
                else "fused" if "--fused" in cmd else "held" if "--compile" in cmd else "eager")
        seeds_arg = cmd[cmd.index("--seeds") + 1]
        key = ("groups" if "--learner-groups" in cmd else "piped" if "--pipelined" in cmd
               else "split" if "," in seeds_arg else cmd[cmd.index("--threads") + 1])
        steps = rates[(mode, key)]
        out = json.dumps({"member_steps_per_s": steps,
                          "updates_per_s": steps / (10 if key in ("piped", "groups") else 5)})
        return subprocess.CompletedProcess(cmd, 0, stdout=out + "\n", stderr="")

    monkeypatch.setattr(bp.subprocess, "run", fake_run)
    out = bp.gil_ceiling(10)
    rel = out["compiled_kernels_release_gil"]
    assert (rel["two_over_one"], rel["split_over_held_population"], rel["one_thread_over_held"]) == (1.57, 1.1, 1.05)
    assert out["compiled"]["two_over_one"] == 1.2 and out["eager"]["two_over_one"] == 1.3
    split = [c for c in calls if "3,2" in c and "--learner-groups" not in c]
    assert len(split) == 3 and "--switch-us" in split[0] and "--compile" in split[0] and "--cpp-wrapper" in split[1]
    assert "--fused" in split[2] and "--compile" not in split[2]
    wrapper = out["compiled_cpp_wrapper"]
    assert (wrapper["two_over_one"], wrapper["split_over_held_population"]) == (1.5, 0.9)
    assert wrapper["pipelined"]["steps_ratio"] == 1.25 and wrapper["pipelined"]["updates_ratio"] == 0.62
    fused = out["fused_update"]
    assert (fused["two_over_one"], fused["split_over_held_population"]) == (1.67, 1.0)
    assert fused["switch_interval_us"] == 100
    assert fused["pipelined"]["steps_ratio"] == 1.2
    assert fused["pipelined"]["split_learners"] == "3,2"
    assert fused["pipelined"]["split_learners_steps_ratio"] == 0.8  # 144 / the fused serial 180
    assert fused["pipelined"]["split_learners_over_held_population"] == 0.72  # 144 / the compiled 200
    groups = [c for c in calls if "--learner-groups" in c]
    assert len(groups) == 1 and "--fused" in groups[0] and groups[0][groups[0].index("--learner-groups") + 1] == "3,2"
    assert "split_learners" not in wrapper["pipelined"]


def test_in_process_vs_separate_times_every_side_with_gil_ceiling(monkeypatch) -> None:
    """Section 6: the 5 single-seed processes are started together and summed, every in-process row gets the
    flags it names, the rounds are interleaved and each rate is the median of its rounds."""
    import json
    import subprocess

    import bench.bench_population as bp

    started: list[list[str]] = []
    separate_rates = iter([50.0] * 5 + [100.0] * 5 + [120.0] * 5 + [110.0] * 5)  # cache warm-up, then 3 rounds

    class FakePopen:
        def __init__(self, cmd, **kwargs):
            started.append(cmd)
            self.rate, self.returncode = next(separate_rates), 0

        def communicate(self, timeout=None):
            return json.dumps({"member_steps_per_s": self.rate}) + "\n", ""

        def poll(self):
            return 0

    runs: list[list[str]] = []
    rates = {"population": [600.0, 500.0, 550.0], "split": [700.0, 400.0, 500.0], "groups": [450.0, 650.0, 600.0]}

    def fake_run(cmd, **kwargs):
        runs.append(cmd)
        key = "groups" if "--learner-groups" in cmd else "split" if "--fused" in cmd else "population"
        out = json.dumps({"member_steps_per_s": rates[key].pop(0), "updates_per_s": 1.0})
        return subprocess.CompletedProcess(cmd, 0, stdout=out + "\n", stderr="")

    monkeypatch.setattr(bp.subprocess, "Popen", FakePopen)
    monkeypatch.setattr(bp.subprocess, "run", fake_run)
    out = bp.in_process_vs_separate(100, warm=10, rounds=3)
    assert len(started) == 20 and all(c[c.index("--seeds") + 1] == "1" and "--compile" in c for c in started)
    assert out["member_steps_per_s_rounds"]["separate_5_processes_compiled"] == [500.0, 600.0, 550.0]
    assert out["member_steps_per_s"]["separate_5_processes_compiled"] == 550.0
    assert out["ratio_vs_separate"] == {"separate_5_processes_compiled": 1.0, "population_compiled": 1.0,
                                        "fused_split_3_2": 0.91, "fused_pipelined_split_learners_3_2": 1.09}
    split = [c for c in runs if "--fused" in c and "--learner-groups" not in c]
    assert all(c[c.index("--seeds") + 1] == "3,2" and c[c.index("--threads") + 1] == "2" for c in split)
    groups = [c for c in runs if "--learner-groups" in c]
    assert all("--pipelined" in c and c[c.index("--seeds") + 1] == "5" for c in groups)
    # interleaved: every round runs each in-process row once before the next round starts
    kinds = ["g" if "--learner-groups" in c else "s" if "--fused" in c else "p" for c in runs]
    assert kinds == ["p", "s", "g"] * 3
