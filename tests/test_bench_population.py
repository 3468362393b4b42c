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
             ("fused", "piped"): 216.0}

    def fake_run(cmd, **kwargs):
        calls.append(cmd)
        mode = ("free" if "--release-kernel-gil" in cmd else "wrapper" if "--cpp-wrapper" in cmd
                else "fused" if "--fused" in cmd else "held" if "--compile" in cmd else "eager")
        key = ("piped" if "--pipelined" in cmd else "split" if "," in cmd[cmd.index("--seeds") + 1]
               else cmd[cmd.index("--threads") + 1])
        steps = rates[(mode, key)]
        out = json.dumps({"member_steps_per_s": steps, "updates_per_s": steps / (10 if key == "piped" else 5)})
        return subprocess.CompletedProcess(cmd, 0, stdout=out + "\n", stderr="")

    monkeypatch.setattr(bp.subprocess, "run", fake_run)
    out = bp.gil_ceiling(10)
    rel = out["compiled_kernels_release_gil"]
    assert (rel["two_over_one"], rel["split_over_held_population"], rel["one_thread_over_held"]) == (1.57, 1.1, 1.05)
    assert out["compiled"]["two_over_one"] == 1.2 and out["eager"]["two_over_one"] == 1.3
    split = [c for c in calls if "3,2" in c]
    assert len(split) == 3 and "--switch-us" in split[0] and "--compile" in split[0] and "--cpp-wrapper" in split[1]
    assert "--fused" in split[2] and "--compile" not in split[2]
    wrapper = out["compiled_cpp_wrapper"]
    assert (wrapper["two_over_one"], wrapper["split_over_held_population"]) == (1.5, 0.9)
    assert wrapper["pipelined"]["steps_ratio"] == 1.25 and wrapper["pipelined"]["updates_ratio"] == 0.62
    fused = out["fused_update"]
    assert (fused["two_over_one"], fused["split_over_held_population"]) == (1.67, 1.0)
    assert fused["switch_interval_us"] == 100
    assert fused["pipelined"]["steps_ratio"] == 1.2
