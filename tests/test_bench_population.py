"""bench_population's suite projection trains with the suite's own algo.* overrides (e.g. algo.compile)."""

from __future__ import annotations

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
