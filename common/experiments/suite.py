"""Experiment suites: a YAML grid of (env, algorithm, seed) runs with one budget and shared `--set` overrides.

A suite file (configs/experiments/<name>.yaml) holds everything a run needs beyond the per-(env, algo) config
it extends, so every hyperparameter is written down in one of the two:

    name: paper-mpe
    budget: 400000                 # train.total_steps of every run
    envs: [simple_tag, simple_adversary]
    algorithms: [maddpg, matd3, permad3, ecl_mad3pg]
    seeds: [0, 1, 2]
    config: configs/{env}/{algo}.yaml   # optional; relative to the repository root
    window: 0.5                    # optional; the report averages episodes in the last 50% of training
    overrides: [train.eval_every=10000, train.eval_episodes=10]

Each run goes to <runs_root>/<name>/<env>__<algo>__s<seed>/ and is trained by
`python -m common.cli train --config CONFIG --set ... --run-id ID --no-progress` (see runner.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from common.config import ConfigError, RunConfig, load_config

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_CONFIG = "configs/{env}/{algo}.yaml"
_KEYS = {"name", "budget", "envs", "algorithms", "seeds", "config", "window", "overrides"}


@dataclass(frozen=True)
class RunSpec:
    """One cell of the grid: which config, which overrides, where it lives."""

    env: str
    algo: str
    seed: int
    config: Path
    overrides: tuple[str, ...]
    run_dir: Path

    @property
    def run_id(self) -> str:
        return self.run_dir.name

    def load(self) -> RunConfig:
        """The resolved config this run trains with (raises ConfigError naming the bad key)."""
        return load_config(self.config, [*self.overrides, f"run_id={self.run_id}"])


@dataclass(frozen=True)
class Suite:
    name: str
    budget: int
    envs: tuple[str, ...]
    algorithms: tuple[str, ...]
    seeds: tuple[int, ...]
    config: str = DEFAULT_CONFIG
    window: float = 0.5
    """Fraction of training (by env steps) at the end whose episodes the report averages."""
    overrides: tuple[str, ...] = field(default_factory=tuple)
    path: Path | None = None

    def runs(self, runs_root: Path) -> list[RunSpec]:
        """Every run of the grid, env-major then algorithm then seed."""
        root = Path(runs_root) / self.name
        out = []
        for env in self.envs:
            for algo in self.algorithms:
                for seed in self.seeds:
                    config = Path(self.config.format(env=env, algo=algo))
                    config = config if config.is_absolute() else REPO_ROOT / config
                    run_dir = root / f"{env}__{algo}__s{seed}"
                    sets = (*self.overrides, f"train.total_steps={self.budget}", f"seed={seed}", f"runs_dir={root}")
                    out.append(RunSpec(env, algo, seed, config, sets, run_dir))
        return out

    def check(self, runs_root: Path) -> list[RunConfig]:
        """Load every run's config before anything starts, so a typo fails the suite, not run 17 of 24."""
        configs = []
        for run in self.runs(runs_root):
            if not run.config.exists():
                raise ConfigError(f"suite {self.name}: {run.run_id}: config {run.config} does not exist")
            cfg = run.load()
            if (cfg.env.name, cfg.algo.name) != (run.env, run.algo):
                raise ConfigError(f"suite {self.name}: {run.config} is env {cfg.env.name!r} algo "
                                  f"{cfg.algo.name!r}, expected {run.env!r} {run.algo!r}")
            configs.append(cfg)
        return configs


def _seq(data: dict[str, Any], key: str, kind: type, where: str) -> tuple:
    value = data.get(key)
    if not isinstance(value, list) or not value or not all(isinstance(v, kind) and not isinstance(v, bool)
                                                            for v in value):
        raise ConfigError(f"{where}: {key}: expected a non-empty list of {kind.__name__}, got {value!r}")
    if len(set(value)) != len(value):
        raise ConfigError(f"{where}: {key}: duplicate entries in {value!r}")
    return tuple(value)


def suite_from_dict(data: dict[str, Any], where: str = "suite", path: Path | None = None) -> Suite:
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: top level must be a mapping")
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise ConfigError(f"{where}: {unknown[0]}: unknown key (known: {', '.join(sorted(_KEYS))})")
    name, budget = data.get("name"), data.get("budget")
    if not isinstance(name, str) or not name or "/" in name:
        raise ConfigError(f"{where}: name: expected a plain non-empty string, got {name!r}")
    if not isinstance(budget, int) or isinstance(budget, bool) or budget < 1:
        raise ConfigError(f"{where}: budget: expected a positive integer (env steps), got {budget!r}")
    window = data.get("window", 0.5)
    if not isinstance(window, int | float) or not 0.0 < window <= 1.0:
        raise ConfigError(f"{where}: window: expected a fraction in (0, 1], got {window!r}")
    overrides = data.get("overrides", []) or []
    if not isinstance(overrides, list) or not all(isinstance(o, str) and "=" in o for o in overrides):
        raise ConfigError(f"{where}: overrides: expected a list of 'dotted.key=value' strings, got {overrides!r}")
    reserved = [o for o in overrides if o.split("=", 1)[0].strip() in ("train.total_steps", "seed", "runs_dir",
                                                                        "run_id")]
    if reserved:
        raise ConfigError(f"{where}: overrides: {reserved[0]!r} is set by the suite (budget, seeds, paths)")
    config = data.get("config", DEFAULT_CONFIG)
    if not isinstance(config, str):
        raise ConfigError(f"{where}: config: expected a path pattern string, got {config!r}")
    return Suite(name=name, budget=budget, envs=_seq(data, "envs", str, where),
                 algorithms=_seq(data, "algorithms", str, where), seeds=_seq(data, "seeds", int, where),
                 config=config, window=float(window), overrides=tuple(overrides), path=path)


def load_suite(path: str | Path) -> Suite:
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read suite: {exc}") from exc
    return suite_from_dict(data, str(path), path)
