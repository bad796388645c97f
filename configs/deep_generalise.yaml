# `ugrl evaluate-deep configs/deep_generalise.yaml --out results/deep_generalise`: the deep agent
# trains on 36 maps of 12 styles (envs.map_styles, 3 a style, seeds 1000..1002, sides 20..48,
# not square) and is evaluated zero-shot on 20 held-out maps of every style (seeds 100..119) and
# on the 16 hand-made maps of envs/maps/handmade (drawn by hand, by another process than the
# generators); the tabular learner starts from scratch on each held-out map. The seed ranges are
# disjoint and `held_out_maps` refuses a held-out map equal to a training map. With
# leave_one_style_out, each style is also left out of training once and evaluated on its own.
# Findings and the ablation of the design: docs/deep.md.
seed: 0
maps:
  train: []
  train_styled:
    styles: [rooms, caves, cave_walk, blocks, spiral, serpentine, diagonal, pillars, ring, side_rooms, hall, mixed]
    count: 3
    size_range: [20, 48]
    first_seed: 1000
  held_out_styled:
    styles: [rooms, caves, cave_walk, blocks, spiral, serpentine, diagonal, pillars, ring, side_rooms, hall, mixed]
    count: 20
    size_range: [20, 48]
    first_seed: 100
  held_out:
    - {path: envs/maps/handmade/cave.txt}
    - {path: envs/maps/handmade/corridor_side_rooms.txt}
    - {path: envs/maps/handmade/courtyard.txt}
    - {path: envs/maps/handmade/diagonal_walls.txt}
    - {path: envs/maps/handmade/irregular.txt}
    - {path: envs/maps/handmade/long_corridor.txt}
    - {path: envs/maps/handmade/loop_divider.txt}
    - {path: envs/maps/handmade/maze_small.txt}
    - {path: envs/maps/handmade/offices.txt}
    - {path: envs/maps/handmade/open_hall.txt}
    - {path: envs/maps/handmade/pillar_field.txt}
    - {path: envs/maps/handmade/spiral.txt}
    - {path: envs/maps/handmade/star.txt}
    - {path: envs/maps/handmade/two_wings.txt}
    - {path: envs/maps/handmade/u_turn.txt}
    - {path: envs/maps/handmade/zigzag.txt}
env:
  clearance: 1.0
  option_range: 30.0
  speed: 1.0
  goal_reward: 1.0
  max_options: 30         # the longest routes (spirals, serpentines) need more than 20 options
  random_start: true      # exploring starts
  max_via: 16             # slots of the padded option space: 2 * 16 options
  grid_size: 16
  option_graph: true      # observe every slot's options (obs["graph"])
agent:
  gamma: 0.99             # per time unit; an option is discounted by gamma ** duration
  learning_rate: 0.0005
  buffer_size: 5000       # the replay buffer is checkpointed with the model: keep it small
  learning_starts: 500
  batch_size: 64
  train_freq: 1           # one gradient step per vector step: 32 samples (train.n_envs)
  gradient_steps: 1
  target_update_interval: 500
  exploration_fraction: 0.3
  exploration_final_eps: 0.05
  net_arch: [64]
  features_dim: 64
  value_iteration: true   # both critics = value iteration over the option graph (to its fixed point) + a residual
  graph_rounds: 0         # no learned message passing: value iteration reaches every hop
  grid_encoder: false     # no CNN on the map tensor: the option graph carries the topology
  reward_learning_rate: 0.001
  reward_gradient_steps: 1
user_reward:
  beta: 1.0
  lam: 0.5
  kappa: 0.6
  horizon: auto           # H_w over every map the agent acts on
  bounded: true
user:
  kind: random            # none | preference | random
  probability: 0.05       # a random applicable option commanded at 5% of the decisions
train:
  total_timesteps: 4000
  n_envs: 32              # envs stepped together: batched action choice, 32 samples a step (docs/deep.md, "Throughput")
  checkpoint_every: 1000
  log_interval: 20
  progress_bar: false
  torch_threads: 1        # one intra-op thread: far faster for these small networks on CPU
  out: runs
evaluate:
  seeds: [0, 1, 2]
  eval_every: 1000        # greedy evaluation over all training maps: kept sparse
  success_threshold: 0.95
  tabular_alpha: 1.0
  tabular_epsilon: 0.3
  command_fit_steps: 200
  adapt_budget: 1000      # samples per held-out map, deep fine-tuning and tabular from scratch
  adapt_every: 25
  leave_one_style_out: true
  workers: 2              # seeds in parallel (local processes)
