seed: 0
run_id: simple_tag__ecl_mad3pg__s0
runs_dir: runs/experiments/dueling-mpe
env:
  name: simple_tag
  max_cycles: 25
  kwargs:
    backend: vecmpe
algo:
  name: ecl_mad3pg
  twin_critics: true
  dueling: true
  dueling_form: max
  dueling_input: others
  policy_delay: 2
  target_noise: 0.0
  target_noise_clip: 0.5
  gamma: 0.85
  tau: 0.01
  actor_lr: 0.001
  critic_lr: 0.0001
  hidden: 64
  batch_size: 64
  grad_clip: 0.5
  logit_reg: 0.001
  gumbel_tau: 1.0
  actor_uses_is_weights: false
  device: cpu
replay:
  kind: clustered
  capacity: 300000
  alpha: 0.6
  beta_start: 0.4
  beta_end: 1.0
  eps: 1.0e-06
  n_strata: 8
  recluster_every: 1000
  cluster_fit_sample: 65536
  kmeans_iters: 10
  min_size_to_sample: 1024
  ecl_allocation: mass
  samples_per_insert: 16.0
  error_buffer: 4000.0
explore:
  kind: epsilon
  noise: 0.1
  warmup_steps: 1000
train:
  total_steps: 100000
  update_every: 100
  updates_per_round: 25
  eval_every: 10000
  eval_episodes: 10
  checkpoint_every: 50000
  log_every_episodes: 10
  torch_threads: 1
cluster:
  router: tcp/127.0.0.1:7447
  exp_batch: 50
  max_unacked: 8
  resend_after_s: 10.0
  weights_every: 50
  prefetch: 2
  sample_count: 4
  sample_timeout_s: 5.0
  checkpoint_every_updates: 2000
  eval_every_s: 30.0
  eval_episodes: 5
  status_every_s: 5.0
  rrd_max_mb: 256.0
  rrd_max_files: 8
  allow_remote: false
  tls_ca: ''
  tls_cert: ''
  tls_key: ''
  mtls: false
  acl_file: ''
  zenoh_extra: {}
