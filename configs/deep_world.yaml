# `ugrl evaluate-deep configs/deep_world.yaml --out results/deep_world`: the deep agent in a
# world beside its floor plan (docs/maps.md, "The world"). It trains on 18 maps of 6 styles
# furnished with slow floor and doors (envs.map_styles.furnish: doors across the narrowest
# passages of the plan's best route, a rug on that route and one elsewhere; seeds 1000..1002)
# and is evaluated zero-shot on maps of the 6 other styles furnished the same way (seeds
# 100..103) and on the hand-made world maps (envs/maps/handmade_world: drawn by hand, another
# process than furnish). Every greedy start is evaluated over every draw of the doors; the
# deep agent's edge model learns what slow floor and unseen doors do to an option's
# duration and applies it on maps it never saw (docs/deep.md, "The world"). Per map: the
# duration ratio against the true expected optimum, plan_ratio (the floor plan's planner
# executed in the world), success, loops, and samples to 95% of the true optimum for deep
# fine-tuning and the tabular learner from scratch. Numbers: docs/results/deep_world.md.
seed: 0
maps:
  train: []
  train_styled:
    styles: [rooms, caves, ring, side_rooms, diagonal, mixed]
    count: 3
    size_range: [20, 40]
    first_seed: 1000
    doors: 2
    rugs: 2
    route_rug: 0.5        # slow floor along the middle half of the plan's best route (envs.map_styles.slow_route)
  held_out_styled:
    styles: [pillars, blocks, hall, spiral, serpentine, cave_walk]
    count: 4
    size_range: [20, 40]
    first_seed: 100
    doors: 1
    rugs: 2
    route_rug: 0.5        # slow floor along the middle half of the plan's best route (envs.map_styles.slow_route)
  held_out:
    - {path: envs/maps/handmade_world/courtyard_gate.txt}
    - {path: envs/maps/handmade_world/offices_door.txt}
    - {path: envs/maps/handmade_world/u_turn_shortcut.txt}
env:
  clearance: 1.0
  option_range: 30.0
  speed: 1.0
  goal_reward: 1.0
  max_options: 30
  random_start: true      # exploring starts
  max_via: 16
  grid_size: 16
  option_graph: true      # the option graph, and with the world its per-option features (obs["world"])
  world_channels: true    # slow floor, doors, doors seen shut (grid channels and obs["world"])
  slow_speed: 0.5         # a fraction of speed on '~'
  door_shut_p: 0.5        # each door shut for a whole episode with this probability
  door_sight: 3.0         # cells from which the robot sees whether a door is shut
  plan: floor             # what the agent observes: the floor plan (geometry, doors open)
agent:
  gamma: 0.99
  learning_rate: 0.0005
  buffer_size: 5000
  learning_starts: 300
  batch_size: 64
  train_freq: 1
  gradient_steps: 1
  target_update_interval: 500
  exploration_fraction: 0.3
  exploration_final_eps: 0.05
  net_arch: [64]
  features_dim: 64
  value_iteration: true   # value iteration over the option graph, its edges corrected by the learned edge model
  graph_rounds: 0
  grid_encoder: false
  reward_learning_rate: 0.001
  reward_gradient_steps: 1
user_reward:
  beta: 1.0
  lam: 0.5
  kappa: 0.6
  horizon: auto           # H_w over every map the agent acts on, of the plan and of the world
  bounded: true
user:
  kind: none
train:
  total_timesteps: 5000
  n_envs: 16
  checkpoint_every: 1000
  log_interval: 20
  progress_bar: false
  torch_threads: 1
  out: runs
evaluate:
  seeds: [0, 1, 2]
  eval_every: 1000
  success_threshold: 0.95
  tabular_alpha: 1.0
  tabular_epsilon: 0.3
  command_fit_steps: 200
  adapt_budget: 10000     # samples per held-out map, deep fine-tuning and tabular from scratch
  adapt_every: 250
  leave_one_style_out: false  # python scripts/bench_deep_world.py --leave-one-style-out: six more trainings a seed
  workers: 2              # seeds in parallel (local processes)
