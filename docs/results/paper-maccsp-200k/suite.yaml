# paper-maccsp-100k's 20 runs extended from 100 000 to 200 000 env steps per run (2026-12-19, this session's
# `budget`; the runs kept their config.yaml, so replay.capacity stays 100 000 and from step 100k on FIFO evicts
# the oldest transitions; resume is exact, so training these settings from scratch to 200k gives the same runs).
#   ecl experiment --suite docs/results/paper-maccsp-200k/suite.yaml --parallel 2
#   ecl report runs/experiments/paper-maccsp-100k --out docs/results/paper-maccsp-200k --crossplay-episodes 0
# Extended in the order ECL-MAD3PG, MADDPG, PerMAD3, MATD3; the report lists what did not reach 200k.
name: paper-maccsp-100k
budget: 200000
envs: [maccsp]
algorithms: [ecl_mad3pg, maddpg, permad3, matd3]
seeds: [0, 1, 2, 3, 4]
config: configs/maccsp/{algo}.yaml
window: 0.5            # report: average reward over episodes in the last 50% of training (steps 100k-200k)
overrides:
  - train.eval_every=10000        # 10 evals: Q-vs-return and task-completion points
  - train.eval_episodes=5
  - train.checkpoint_every=20000
  - replay.capacity=100000         # paper-maccsp-100k's: half of this budget, FIFO beyond
  - train.log_every_episodes=10
