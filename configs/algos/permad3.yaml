# PerMAD3: twin dueling critics + proportional prioritised replay (sum-tree; Schaul et al. 2016:
# alpha 0.6, beta 0.4 -> 1, eps 1e-6).
algo:
  name: permad3
  twin_critics: true
  dueling: true
  policy_delay: 2
replay:
  kind: per
  alpha: 0.6
  beta_start: 0.4
  beta_end: 1.0
  eps: 1.0e-6
