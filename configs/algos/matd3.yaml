# MATD3 (Ackermann et al. 2019): twin critics, min of the two targets, delayed actor/target updates.
# Target-policy smoothing is an option (algo.target_noise > 0); off by default for discrete actions,
# where the target action is a greedy one-hot (see docs/architecture.md).
algo:
  name: matd3
  twin_critics: true
  dueling: false
  policy_delay: 2
replay:
  kind: uniform
