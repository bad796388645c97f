# HG-DAgger and IWR, tabular and deep, beside the deep bounded user reward, every deep method
# starting from scratch (no deep_pretrained: configs/eval_deep_peers.yaml starts them from a
# trained deep_generalise run instead):
#   ugrl evaluate configs/eval_deep_imitation.yaml --out results/eval_imitation
# Findings: docs/results/deep_imitation.md.
backend: local
command_episodes: 20
env:
  clearance: 1.0
  goal_reward: 1.0
  max_options: 40
  option_range: 30.0
  random_start: true
  speed: 1.0
episodes: 100
learner:
  alpha: 1.0
  deep:
    agent:
      batch_size: 64
      buffer_size: 20000
      features_dim: 64
      graph_rounds: 0
      grid_encoder: false
      learning_rate: 0.0005
      learning_starts: 500
      net_arch:
      - 64
      target_update_interval: 50
      train_freq: 2
      value_iteration: true
    env:
      grid_size: 16
      max_via: 16
      option_graph: true
    episode_scale: 0.3
    epsilon: 0.3
  epsilon: 0.3
  gamma: 0.99
maps:
- label: cave
  map:
    path: envs/maps/handmade/cave.txt
- label: offices
  map:
    path: envs/maps/handmade/offices.txt
methods:
- hg_dagger
- iwr
- deep_ours
- deep_hg_dagger
- deep_iwr
peers:
  advise_consistency: 0.8
  deep_advise_temperature: 0.02
  deep_coach_batch_size: 32
  deep_coach_entropy: 0.01
  deep_coach_gradient_steps: 4
  deep_coach_learning_rate: 0.1
  deep_coach_temperature: 0.02
  deep_imitation_gradient_steps: 8
  deep_imitation_learning_rate: 0.01
  deep_imitation_temperature: 0.02
  deep_tamer_batch_size: 32
  deep_tamer_gradient_steps: 4
  deep_tamer_learning_rate: 0.001
  iwr_share: 0.5
  tamer_credit_window: 2.0
  tamer_decay: 0.999
  tamer_weight: 1.0
  unbounded_beta: 1.0
seed_offset: 0
seeds: 3
user_reward:
  beta: 1.0
  bounded: true
  horizon: auto
  kappa: 0.6
  lam: 0.5
users:
- none
- helpful
- adversarial
- conflicting
- loop
workers: 2
