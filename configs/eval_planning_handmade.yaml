# `ugrl evaluate configs/eval_planning_handmade.yaml --out DIR`: the planner's adoption of a
# helpful user's subgoal on three hand-made maps (drawn without the generators; the
# preferred subgoal chosen by `auto`), ours with and without planning against the planned
# peers; otherwise configs/eval_peers.yaml. Results: docs/planning.md.
seeds: 10
seed_offset: 0
episodes: 300
command_episodes: 100
workers: 2
backend: local
ray_address: null
methods:
- ours
planned_methods:
- ours
- advise
- tamer
- tamer_control
users:
- none
- helpful
maps:
- label: offices
  map:
    path: envs/maps/handmade/offices.txt
- label: two_wings
  map:
    path: envs/maps/handmade/two_wings.txt
- label: courtyard
  map:
    path: envs/maps/handmade/courtyard.txt
env:
  clearance: 1.0
  option_range: 30.0
  speed: 1.0
  goal_reward: 1.0
  max_options: 40
  random_start: true
learner:
  gamma: 0.99
  alpha: 1.0
  epsilon: 0.3
  planning: 30
user_reward:
  beta: 1.0
  lam: 0.5
  kappa: 0.6
  horizon: auto
  bounded: true
user_params:
  noisy_error: 0.3
  sparse_rate: 0.3
  random_probability: 0.3
  loop_laps: 3
peers:
  unbounded_beta: 1.0
  advise_consistency: 0.8
  lookahead_scale: 1.0
  dynamic_scale: 1.0
  dynamic_alpha_phi: 0.5
  tamer_weight: 1.0
  tamer_decay: 0.999
  tamer_alpha_h: 0.5
  tamer_credit_window: 2.0
