#!/usr/bin/env bash
# Learning check (not in CI): ECL-MAD3PG and MADDPG on simple_adversary at a fixed budget, same seed.
# Prints each run's final evaluation (team rewards, Q RMSE per agent). Budget: STEPS env steps (default 60000).
set -euo pipefail
cd "$(dirname "$0")/.."
STEPS=${STEPS:-60000}
SEED=${SEED:-0}
for algo in ecl_mad3pg maddpg; do
  .venv/bin/ecl train --config configs/simple_adversary/$algo.yaml --no-progress --json \
    --set train.total_steps=$STEPS --set train.eval_episodes=20 --set seed=$SEED \
    --run-id learning-check__${algo}__s${SEED}__${STEPS} > runs/learning-check-$algo.json
  .venv/bin/python - "$algo" <<'PY'
import json, sys
algo = sys.argv[1]
out = json.load(open(f"runs/learning-check-{algo}.json"))
ev = out["final_eval"]
view = "min" if "min" in ev["q"] else "q1"
print(f"{algo}: reward per team {ev['reward_per_team']}")
print(f"{algo}: Q RMSE ({view}) " + ", ".join(f"{a}={f['rmse']:.3f} (bias {f['bias']:+.3f})" for a, f in ev["q"][view].items()))
PY
done
