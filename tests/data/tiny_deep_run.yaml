# The smallest deep run that trains, checkpoints and resumes in seconds (the kill and
# resume tests, scripts/probe_robustness.py).
seed: 0
maps:
  train:
  - generate:
      size: 20
      seed: 0
env:
  max_options: 8
  random_start: true
  max_via: 8
  grid_size: 8
agent:
  buffer_size: 100
  learning_starts: 8
  target_update_interval: 20
user:
  kind: random
  probability: 0.3
train:
  total_timesteps: 48
  checkpoint_every: 16
  log_interval: 100
evaluate:
  eval_every: 1000
