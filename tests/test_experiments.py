"""Experiment suites end to end: `ecl experiment` on the smoke suite (2 algorithms x simple_tag x 1 seed, 400
steps), a second invocation skipping finished runs, an interrupted run resuming exactly from its checkpoint, and
`ecl report` writing tables with finite numbers, non-empty PNGs and the cross-play table.

Every subprocess runs with a timeout; on expiry it gets SIGTERM by pid (the suite runner then ends its own
children by pid) and SIGKILL if it is still there.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from common import checkpoint as ckpt
from common.config import ConfigError
from common.experiments.runs import load_run
from common.experiments.suite import load_suite, suite_from_dict
from services.cli import main

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "configs/experiments/smoke.yaml"
RUNS = ("simple_tag__maddpg__s0", "simple_tag__ecl_mad3pg__s0")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def cli(args: list[str], timeout: float = 300.0) -> subprocess.CompletedProcess:
    """`python -m services.cli ARGS` with a timeout that ends the process (and through it its children) by pid."""
    proc = subprocess.Popen([sys.executable, "-m", "services.cli", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.terminate()
        try:
            out, err = proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate(timeout=15)
        pytest.fail(f"ecl {' '.join(args)} timed out after {timeout} s\n{out}\n{err}")
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def experiment(runs_root: Path) -> subprocess.CompletedProcess:
    done = cli(["experiment", "--suite", str(SMOKE), "--runs-dir", str(runs_root), "--parallel", "2",
                "--no-progress"])
    assert done.returncode == 0, done.stdout + done.stderr
    return done


def interrupt_after_first_checkpoint(run_dir: Path) -> None:
    """Make `run_dir` look like a run killed after its step-200 checkpoint (it had written metrics up to 400).

    Re-creates the first 200 steps with the run's own command (training is deterministic and maddpg's uniform
    replay does not depend on the budget), then appends the original rows after step 200, as an interrupted run
    would have left them.
    """
    done = json.loads((run_dir / "DONE").read_text())
    rows_after = [line for line in (run_dir / "metrics.jsonl").read_text().splitlines()
                  if json.loads(line)["step"] > 200]
    shutil.rmtree(run_dir)
    first = done["commands"][0]
    again = cli([*first[first.index("train"):], "--set", "train.total_steps=200"])
    assert again.returncode == 0, again.stderr
    assert ckpt.latest_checkpoint(run_dir / "checkpoints").name == "step_200"
    with open(run_dir / "metrics.jsonl", "a") as f:
        f.write("\n".join(rows_after) + "\n")
    assert not (run_dir / "DONE").exists()


@pytest.fixture(scope="module")
def suite_runs(tmp_path_factory: pytest.TempPathFactory) -> dict:
    root = tmp_path_factory.mktemp("experiments")
    first = experiment(root)
    suite_dir = root / "smoke"
    maddpg = suite_dir / RUNS[0]
    reference = torch.load(ckpt.latest_checkpoint(maddpg / "checkpoints") / "learner.pt", weights_only=True)
    reference_rows = load_run(maddpg)
    second = experiment(root)
    interrupt_after_first_checkpoint(maddpg)
    third = experiment(root)
    out = root / "report"
    report = cli(["report", str(suite_dir), "--out", str(out), "--crossplay-episodes", "3"])
    assert report.returncode == 0, report.stdout + report.stderr
    return {"root": root, "dir": suite_dir, "out": out, "first": first, "second": second, "third": third,
            "reference": reference, "reference_rows": reference_rows}


def test_suite_runs_every_cell_and_marks_it_done(suite_runs: dict) -> None:
    for run_id in RUNS:
        run_dir = suite_runs["dir"] / run_id
        done = json.loads((run_dir / "DONE").read_text())
        assert done["total_steps"] == 400 and done["budget"] == 400
        assert f"[done] {run_id}" in suite_runs["first"].stdout
        assert [p.name for p in (run_dir / "checkpoints").iterdir() if p.is_dir()] == ["step_400"]  # pruned
    assert (suite_runs["dir"] / "suite.yaml").exists()


def test_second_invocation_skips_finished_runs(suite_runs: dict) -> None:
    out = suite_runs["second"].stdout
    assert "[skip] 2 finished run(s) of 2" in out and "[start]" not in out


def test_interrupted_run_resumes_from_its_checkpoint_exactly(suite_runs: dict) -> None:
    out = suite_runs["third"].stdout
    assert f"[start] {RUNS[0]} (resume)" in out and RUNS[1] not in out.replace("[skip]", "")
    run_dir = suite_runs["dir"] / RUNS[0]
    assert "resumed from" in (run_dir / "experiment.log").read_text()
    done = json.loads((run_dir / "DONE").read_text())
    assert done["commands"][-1][done["commands"][-1].index("--resume") + 1] == str(run_dir)
    resumed = torch.load(ckpt.latest_checkpoint(run_dir / "checkpoints") / "learner.pt", weights_only=True)
    for name, t in suite_runs["reference"]["actor"].items():
        assert torch.equal(t, resumed["actor"][name]), f"actor.{name} differs after resume"
    ref, now = suite_runs["reference_rows"], load_run(run_dir)
    assert [r["episode"] for r in now.episodes] == [r["episode"] for r in ref.episodes]  # duplicates dropped
    assert [r["reward_per_team"] for r in now.episodes] == [r["reward_per_team"] for r in ref.episodes]
    assert [r["step"] for r in now.evals] == [200, 400]


def _finite_stats(value: object) -> list[float]:
    """Every mean of every [mean, std, n] triple in results.json."""
    if isinstance(value, dict):
        return [x for v in value.values() for x in _finite_stats(v)]
    if isinstance(value, list) and len(value) == 3 and isinstance(value[2], int) and value[2] > 0:
        return [value[0]]
    if isinstance(value, list):
        return [x for v in value for x in _finite_stats(v)]
    return []


def test_report_tables_plots_and_crossplay(suite_runs: dict) -> None:
    out = suite_runs["out"]
    readme = (out / "README.md").read_text()
    for heading in ("## Summary", "### Average reward (Table 12)", "### Q estimate against the true return (Table 14)",
                    "### Cross-play", "## Hyperparameters", "## Runs", "## Reproduce"):
        assert heading in readme, heading
    assert "| ECL-MAD3PG | 1047.166 |" in readme and "| MADDPG | 25.956 |" in readme
    assert "adversary algo ↓ / good algo →" in readme and "RMSE < MADDPG RMSE" in readme
    assert "ecl experiment --suite" in readme and "--resume" in readme
    results = json.loads((out / "results.json").read_text())
    section = results["sections"]["simple_tag"]
    means = _finite_stats(section["rewards"]) + _finite_stats(section["q"]) + _finite_stats(section["crossplay"])
    assert len(means) >= 2 * 3 + 2 * 4 + 4 * 2 and all(math.isfinite(m) for m in means)
    assert set(section["crossplay"]["pairs"]) == {"maddpg", "ecl_mad3pg"}
    assert results["commit"]["commit"] is None or len(results["commit"]["commit"]) == 40
    for png in ("rewards_simple_tag.png", "q_simple_tag.png", "rmse_simple_tag.png"):
        data = (out / png).read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 5000, png
        assert f"]({png})" in readme
    assert sorted(p.name for p in (out / "configs").iterdir()) == sorted(f"{r}.yaml" for r in RUNS)


def test_dry_run_lists_states_and_commands(suite_runs: dict, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["experiment", "--suite", str(SMOKE), "--runs-dir", str(suite_runs["root"]), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert all(f"{r}: done" in out for r in RUNS)
    assert main(["experiment", "--suite", str(SMOKE), "--runs-dir", str(tmp_path), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert f"{RUNS[0]}: fresh: " in out and "--run-id" in out and not (tmp_path / "smoke").exists()


@pytest.mark.parametrize("name", ["smoke", "paper-mpe", "paper-maccsp", "paper-maccsp-100k", "ablation-mpe"])
def test_shipped_suites_validate(name: str, tmp_path: Path) -> None:
    suite = load_suite(ROOT / f"configs/experiments/{name}.yaml")
    assert suite.name == name and suite.budget > 0
    missing = [r.config for r in suite.runs(tmp_path) if not r.config.exists()]
    if missing:
        pytest.skip(f"configs not written yet: {missing[0]}")
    configs = suite.check(tmp_path)
    assert all(c.train.total_steps == suite.budget for c in configs)
    assert {(c.env.name, c.algo.name, c.seed) for c in configs} == {
        (e, v.algo, s) for e in suite.envs for v in suite.all_variants for s in suite.seeds}
    assert len(configs) == len(suite.envs) * len(suite.all_variants) * len(suite.seeds)


def test_the_100k_maccsp_suite_is_paper_maccsp_with_a_longer_budget() -> None:
    """Only the budget and what scales with it differ, so its report reads as paper-maccsp's at 100k."""
    short, long = (load_suite(ROOT / f"configs/experiments/{n}.yaml") for n in ("paper-maccsp", "paper-maccsp-100k"))
    assert (long.budget, short.budget) == (100_000, 30_000)
    assert (long.envs, long.seeds, long.window) == (short.envs, short.seeds, short.window)
    assert sorted(v.algo for v in long.all_variants) == sorted(v.algo for v in short.all_variants)
    scaled = ("train.eval_every", "train.checkpoint_every", "replay.capacity")
    kept = [o for o in short.overrides if not o.startswith(scaled)]
    assert [o for o in long.overrides if not o.startswith(scaled)] == kept
    assert "replay.capacity=100000" in long.overrides


@pytest.mark.parametrize("patch, message", [
    ({"budgett": 1}, "budgett: unknown key"),
    ({"budget": 0}, "budget: expected a positive integer"),
    ({"seeds": [0, 0]}, "seeds: duplicate"),
    ({"algorithms": []}, "algorithms: expected a non-empty list"),
    ({"overrides": ["train.total_steps=5"]}, "is set by the suite"),
    ({"overrides": ["no_equals"]}, "overrides: expected a list"),
    ({"window": 1.5}, "window: expected a fraction"),
])
def test_suite_errors_name_the_key(patch: dict, message: str) -> None:
    base = {"name": "t", "budget": 10, "envs": ["simple_tag"], "algorithms": ["maddpg"], "seeds": [0]}
    with pytest.raises(ConfigError, match=message):
        suite_from_dict({**base, **patch})


def test_check_rejects_a_run_override_typo(tmp_path: Path) -> None:
    suite = suite_from_dict({"name": "t", "budget": 10, "envs": ["simple_tag"], "algorithms": ["maddpg"],
                             "seeds": [0], "overrides": ["train.eval_evry=5"]})
    with pytest.raises(ConfigError, match=r"train\.eval_evry: unknown key"):
        suite.check(tmp_path)


TINY = ["replay.capacity=2000", "replay.min_size_to_sample=100", "explore.warmup_steps=100"]
"""Settings under which a 400-step budget trains (the suite refuses a budget that never reaches an update)."""


def _suite_file(tmp_path: Path, **extra: object) -> Path:
    data = {"name": "t", "budget": 400, "envs": ["simple_tag"], "algorithms": ["maddpg"], "seeds": [0],
            "overrides": TINY, **extra}
    path = tmp_path / "suite.yaml"
    path.write_text(json.dumps(data))
    return path


def test_a_failing_run_is_reported_and_not_marked_done(tmp_path: Path) -> None:
    suite = _suite_file(tmp_path, overrides=[*TINY, "env.kwargs={bogus_kwarg: 1}"])  # loads; the env rejects it
    res = cli(["experiment", "--suite", str(suite), "--runs-dir", str(tmp_path / "runs"), "--no-progress"])
    assert res.returncode == 1 and "[failed] simple_tag__maddpg__s0: rc=1" in res.stdout
    assert "bogus_kwarg" in res.stdout  # the log tail is shown
    assert not (tmp_path / "runs/t/simple_tag__maddpg__s0/DONE").exists()


def test_run_timeout_ends_the_child_and_a_second_runner_is_locked_out(tmp_path: Path) -> None:
    import fcntl

    suite = _suite_file(tmp_path)
    res = cli(["experiment", "--suite", str(suite), "--runs-dir", str(tmp_path / "runs"), "--run-timeout", "0.5",
               "--no-progress"])
    assert res.returncode == 1 and "[timeout] simple_tag__maddpg__s0" in res.stdout
    (tmp_path / "runs/t").mkdir(parents=True, exist_ok=True)
    with open(tmp_path / "runs/t/.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert main(["experiment", "--suite", str(suite), "--runs-dir", str(tmp_path / "runs"), "--no-progress"]) == 2


def _pids_mentioning(text: str) -> list[int]:
    """Live processes whose command line contains `text` (this machine's /proc)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if text.encode() in (d / "cmdline").read_bytes():
                    out.append(int(d.name))
            except OSError:
                continue
    return out


def test_sigterm_stops_the_suite_and_every_child_it_started(tmp_path: Path) -> None:
    """SIGTERM to `ecl experiment` while its jobs run: it ends every child by pid, says how to resume, exits 130,
    and the children are gone. The handler only records the signal (common/experiments/runner.py `_SignalStop`),
    so it cannot land inside Popen or between a run's segment and its DONE."""
    import select
    import signal
    import time

    runs = tmp_path / "runs"
    proc = subprocess.Popen([sys.executable, "-m", "services.cli", "experiment", "--suite", str(SMOKE),
                             "--runs-dir", str(runs), "--parallel", "2", "--no-progress"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    lines: list[str] = []
    try:
        deadline = time.monotonic() + 120
        while sum("[start]" in x for x in lines) < 2 and time.monotonic() < deadline:
            ready, _, _ = select.select([proc.stdout], [], [], 1.0)
            if ready:
                line = proc.stdout.readline()
                if not line:
                    break
                lines.append(line)
        assert sum("[start]" in x for x in lines) == 2, "".join(lines)
        assert len(_pids_mentioning(str(runs))) >= 3  # the runner and its two `ecl train` children
        proc.send_signal(signal.SIGTERM)
        rest, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == 130, "".join(lines) + rest
    assert "[stopped]" in rest and "interrupted (signal 15)" in rest, rest
    deadline = time.monotonic() + 10
    while _pids_mentioning(str(runs)) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert _pids_mentioning(str(runs)) == []
