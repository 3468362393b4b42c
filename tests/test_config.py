"""Config loading: every shipped config validates; bad keys, types and values fail naming the key."""

from __future__ import annotations

from pathlib import Path

import pytest

from common.config import ConfigError, load_config

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted(p for p in (ROOT / "configs").glob("*/*.yaml")
                 if not p.name.startswith("_") and p.parent.name not in ("algos", "experiments"))
FLAGS = {  # algorithm -> (twin, dueling, delay, replay)
    "maddpg": (False, False, 1, "uniform"), "matd3": (True, False, 2, "uniform"),
    "permad3": (True, True, 2, "per"), "ecl_mad3pg": (True, True, 2, "clustered"),
}


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: f"{p.parent.name}/{p.stem}")
def test_shipped_configs_load_with_the_algorithms_flags(path: Path) -> None:
    cfg = load_config(path)
    assert cfg.algo.name == path.stem and cfg.env.name == path.parent.name
    a = cfg.algo
    assert (a.twin_critics, a.dueling, a.policy_delay, cfg.replay.kind) == FLAGS[path.stem]


def test_paper_hyperparameters_tables_4_and_7() -> None:
    tag = load_config(ROOT / "configs/simple_tag/ecl_mad3pg.yaml")
    adv = load_config(ROOT / "configs/simple_adversary/maddpg.yaml")
    assert (tag.algo.actor_lr, tag.algo.critic_lr, tag.algo.gamma, tag.algo.batch_size) == (1e-3, 1e-4, 0.85, 64)
    assert (adv.algo.actor_lr, adv.algo.critic_lr, adv.algo.gamma, adv.replay.capacity) == (1e-3, 2e-4, 0.9, 300000)
    assert tag.explore.noise == 0.1


def test_overrides_are_typed_and_checked() -> None:
    path = ROOT / "configs/simple_tag/maddpg.yaml"
    cfg = load_config(path, ["algo.gamma=0.5", "train.total_steps=300", "env.kwargs={num_obstacles: 1}"])
    assert cfg.algo.gamma == 0.5 and cfg.train.total_steps == 300 and cfg.env.kwargs == {"num_obstacles": 1}
    with pytest.raises(ConfigError, match=r"algo\.gama: unknown key"):
        load_config(path, ["algo.gama=0.5"])
    with pytest.raises(ConfigError, match=r"train\.total_steps: expected an integer"):
        load_config(path, ["train.total_steps=lots"])
    with pytest.raises(ConfigError, match=r"replay\.kind"):
        load_config(path, ["replay.kind=fancy"])
    with pytest.raises(ConfigError, match=r"algo\.gamma: must be in"):
        load_config(path, ["algo.gamma=1.5"])
    with pytest.raises(ConfigError, match="expected dotted.key=value"):
        load_config(path, ["algo.gamma"])


def test_bad_file_names_the_key(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("algo:\n  twin_critics: maybe\n")
    with pytest.raises(ConfigError, match=r"algo\.twin_critics: expected true/false"):
        load_config(bad)
    bad.write_text("trainer:\n  steps: 3\n")
    with pytest.raises(ConfigError, match=r"trainer: unknown key"):
        load_config(bad)
    loop = tmp_path / "loop.yaml"
    loop.write_text("extends: loop.yaml\n")
    with pytest.raises(ConfigError, match="extends itself"):
        load_config(loop)


@pytest.mark.parametrize("service", ["router", "buffer", "learner", "rollout", "evaluator"])
def test_every_service_refuses_a_bad_config_at_start_naming_the_key(service: str) -> None:
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", f"services.{service}", "--config",
                          str(ROOT / "configs/simple_tag/ecl_mad3pg.yaml"), "--set", "cluster.exp_bach=5"],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "cluster.exp_bach: unknown key" in out.stderr, out.stderr
