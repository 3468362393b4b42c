"""bench_gil_release: the GIL benchmark's wiring, on its eager variant (no build), with no timing asserted."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from bench import bench_gil_release, run_all


def test_it_reports_both_threads_fractions_for_each_variant_asked() -> None:
    out = bench_gil_release.run(variants=("eager",), seconds=0.2)
    row = out["eager"]
    assert set(row) == {"graph_calls_per_s", "graph_beside_python", "python_beside_graph", "cores_used"}
    assert row["graph_calls_per_s"] > 0 and row["graph_beside_python"] >= 0 and row["python_beside_graph"] > 0
    assert row["cores_used"] == pytest.approx(row["graph_beside_python"] + row["python_beside_graph"], abs=0.02)
    assert out["shapes"]["groups"] == bench_gil_release.GROUPS


def test_the_short_switch_variant_runs_and_restores_the_interval(tmp_path) -> None:
    before = sys.getswitchinterval()
    row = bench_gil_release.measure("eager" + bench_gil_release.SHORT_SWITCH, 0.1, tmp_path)
    assert row["graph_calls_per_s"] > 0
    assert sys.getswitchinterval() == before


def test_an_unknown_variant_is_refused_naming_the_choices() -> None:
    with pytest.raises(ValueError, match="one of eager, compile"):
        bench_gil_release.build("jit", Path("."))


def test_make_bench_runs_it() -> None:
    assert "bench_gil_release" in run_all.BENCHES
