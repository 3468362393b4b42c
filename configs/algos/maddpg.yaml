# MADDPG (Lowe et al. 2017): one centralised critic per agent, deterministic actors, uniform replay.
algo:
  name: maddpg
  twin_critics: false
  dueling: false
  policy_delay: 1
replay:
  kind: uniform
