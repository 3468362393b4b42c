"""Report pieces on hand-made numbers: summary verdicts, metrics de-duplication after a resume, the window."""

from __future__ import annotations

import json
from pathlib import Path

import yaml

from common.config import RunConfig, to_dict
from common.experiments import claims
from common.experiments.runs import load_run, mean_std, task_completion, window_reward


def _stats(values: dict[str, float], std: float = 1.0, n: int = 3) -> dict[str, dict]:
    return {a: {"sum": (v, std, n), "adversary": (v, std, n), "good": (-v, std, n)} for a, v in values.items()}


def test_reward_claim_supported_when_ecl_leads_in_the_papers_order() -> None:
    text = claims.reward_claim("simple_tag", _stats({"ecl_mad3pg": 10, "permad3": 8, "matd3": 5, "maddpg": 1}),
                               ["adversary", "good"])
    assert "highest average reward" in text and "supported by the means" in text and " matches the paper's" in text
    assert "larger than the seed std" in text


def test_reward_claim_not_supported_and_noise_noted() -> None:
    text = claims.reward_claim("simple_adversary", _stats({"ecl_mad3pg": 1.0, "maddpg": 1.5}, std=2.0),
                               ["adversary", "good"])
    assert "not the best by the means (MADDPG is" in text and "within seed noise" in text and "does not match" in text


def test_rmse_and_task_claims() -> None:
    q = {"ecl_mad3pg": {"rmse": (2.0, 0.1, 3)}, "maddpg": {"rmse": (5.0, 0.2, 3)}}
    assert "RMSE < MADDPG RMSE supported by the means" in claims.rmse_claim("simple_tag", q)
    q["ecl_mad3pg"]["rmse"] = (6.0, 0.1, 3)
    assert "not supported by the means" in claims.rmse_claim("simple_tag", q)
    assert "not recorded" in claims.task_claim(None)
    tasks = {"ecl_mad3pg": {"window": (0.7, 0.1, 3)}, "maddpg": {"window": (0.2, 0.1, 3)}}
    assert "ECL-MAD3PG highest **supported**" in claims.task_claim(tasks)
    tasks["maddpg"]["window"] = (0.7, 0.0, 3)
    assert "**not supported** (tied)" in claims.task_claim(tasks)


def _write_run(run_dir: Path, rows: list[dict], total_steps: int = 100) -> None:
    run_dir.mkdir(parents=True)
    cfg = to_dict(RunConfig())
    cfg["train"]["total_steps"] = total_steps
    (run_dir / "config.yaml").write_text(yaml.safe_dump(cfg))
    (run_dir / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")


def _episode(i: int, reward: float, **extra: object) -> dict:
    return {"kind": "episode", "step": 25 * (i + 1), "episode": i, "reward_per_team": {"adversary": reward,
            "good": -reward}, "reward_per_agent": {"adversary_0": reward, "agent_0": -reward}, **extra}


def test_resumed_rows_replace_the_interrupted_ones_and_the_window_is_the_tail(tmp_path: Path) -> None:
    stale = [_episode(2, 99.0), _episode(3, 99.0), {"kind": "eval", "step": 100, "view": "q1", "q": {}}]
    fresh = [_episode(2, 3.0), _episode(3, 4.0), {"kind": "eval", "step": 100, "view": "min", "q": {}}]
    _write_run(tmp_path / "r", [_episode(0, 1.0), _episode(1, 2.0), *stale, *fresh])
    run = load_run(tmp_path / "r")
    assert [r["episode"] for r in run.episodes] == [0, 1, 2, 3]
    assert [r["reward_per_team"]["adversary"] for r in run.episodes] == [1.0, 2.0, 3.0, 4.0]
    assert len(run.evals) == 1 and run.evals[0]["view"] == "min"
    assert window_reward(run, "adversary", 0.5) == 3.5  # episodes ending at steps 75 and 100 of 100
    assert window_reward(run, "sum", 1.0) == 0.0
    assert task_completion(run, 0.5) is None


def test_task_completion_from_episode_rows(tmp_path: Path) -> None:
    rows = [_episode(i, 0.0, task_completed=i % 2 == 1) for i in range(4)]
    _write_run(tmp_path / "r", rows)
    assert task_completion(load_run(tmp_path / "r"), 0.5)["window"] == 0.5


def test_mean_std_over_seeds() -> None:
    assert mean_std([1.0, 3.0]) == (2.0, 2.0 ** 0.5, 2)
    assert mean_std([5.0]) == (5.0, 0.0, 1)
    assert mean_std([float("nan")])[2] == 0
