# The paper's MPE experiments (Sec. 4.3: Tables 12, 13, 14; Figures 10, 11) on this 2-core machine:
# 4 algorithms x 2 envs x 3 seeds = 24 single-process runs of `ecl train`.
#   ecl experiment --suite configs/experiments/paper-mpe.yaml --parallel 2
#   ecl report runs/experiments/paper-mpe            # -> docs/results/paper-mpe/
#
# Budget used for the committed results: 40000 env steps per run (24 x (40000 x 2.0 ms + 20 s) = 40 CPU-min,
# ~25-40 min wall at --parallel 2 on the shared machine), chosen to fit the session that produced them.
# For a closer reproduction set budget: 300000 (arithmetic below, ~2.1 h at --parallel 2).
# Budget (env steps = joint transitions; an episode is 25 steps). Measured on this machine (2026-12-13,
# shared with other jobs, so CPU seconds rather than wall time), marginal user+sys CPU per env step of
# `ecl train` (difference of a 15000- and a 5000-step run: 25 updates of batch 64 per 100 steps, 1 thread):
#   simple_tag:       ecl_mad3pg 1.69 ms, maddpg 1.84 ms, permad3 2.37 ms
#   simple_adversary: ecl_mad3pg 1.98 ms, maddpg 1.58 ms, permad3 1.93 ms         -> take 2.0 ms per step.
# Fixed cost per run: start-up + 1000 warm-up steps ~ 10 s; 31 evals x 10 episodes x (25 + 29..44 steps past
# the limit) ~ 10 s.  Per run: 300000 x 2.0 ms + 20 s = 620 CPU s ~ 10 min.
# Suite: 24 x 620 s = 14900 CPU s = 4.1 h with --parallel 1, ~2.1 h with --parallel 2 (one run per core).
# The paper trained 8M (simple_tag) and 3M (simple_adversary) rounds; 300k steps = 12000 episodes per run.
# Disk: each checkpoint holds the 300k-slot replay (simple_tag 174 MB, simple_adversary ~80 MB); the runner
# keeps only the final one of a finished run (~3 GB for the suite).
#
# Hyperparameters: configs/<env>/<algo>.yaml (paper Tables 4, 7, 16) plus the overrides below.
name: paper-mpe
budget: 40000
envs: [simple_tag, simple_adversary]
algorithms: [maddpg, matd3, permad3, ecl_mad3pg]
seeds: [0, 1, 2]
window: 0.5            # report: average reward over episodes in the last 50% of training (steps 20k-40k)
overrides:
  - train.eval_every=5000         # 8 evals: points of the Q-vs-return curves (Fig. 5/11)
  - train.eval_episodes=10        # greedy episodes per eval for Q RMSE / bias (Table 14)
  - train.checkpoint_every=20000  # an interrupted run loses at most ~1 min of training
  - train.log_every_episodes=10
