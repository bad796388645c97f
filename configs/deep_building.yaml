# `ugrl evaluate-deep configs/deep_building.yaml --out results/deep_building`: the deep agent on
# building floors. It trains on small and medium floors (envs.buildings: 4 styles x 3 floors,
# sides 150..300, 24..64 via points, seeds 1000..1002) and is evaluated zero-shot on held-out
# building-scale floors (4 styles x 2 floors, sides 300..1000, 64..256 via points, seeds
# 100..101) and on the 5 hand-made floors of envs/maps/handmade_building (88..142 via points,
# drawn by another process than the generator). The tabular learner starts from scratch on each
# held-out floor. `ugrl benchmark --scale` measures the deep columns on this config, with
# env.max_via set to each floor's via points.
#
# env.option_graph: sparse observes the options as an edge list (env.max_edges rows, default
# min(2 K (K - 1), 64 K)): the dense K x K graph would make an observation 0.28 MB and the
# replay buffer 2.8 GB at 256 via points (docs/results/scale.md).
seed: 0
maps:
  train: []
  train_building:
    styles: [corridor_rooms, ward, open_plan, wings]
    count: 3
    size_range: [150, 300]
    via_range: [24, 64]
    first_seed: 1000
  held_out_building:
    styles: [corridor_rooms, ward, open_plan, wings]
    count: 2
    size_range: [300, 1000]
    via_range: [64, 256]
    first_seed: 100
  held_out:
    - {path: envs/maps/handmade_building/care_home.txt}
    - {path: envs/maps/handmade_building/hospital_ward.txt}
    - {path: envs/maps/handmade_building/office_floor.txt}
    - {path: envs/maps/handmade_building/school.txt}
    - {path: envs/maps/handmade_building/clinic_ring.txt}
env:
  clearance: 1.0
  option_range: 30.0
  speed: 1.0
  goal_reward: 1.0
  max_options: 150        # building routes take up to ~90 options from start (34 on clinic_ring)
  random_start: true      # exploring starts
  max_via: 256            # slots of the option space: up to 256 via points a floor
  grid_size: 16
  option_graph: sparse    # observe the options that exist as an edge list (obs["edges"])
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
  value_iteration: true   # both critics = value iteration over the option graph + a residual
  graph_rounds: 0
  grid_encoder: false     # the option graph carries the topology
  reward_learning_rate: 0.001
  reward_gradient_steps: 1
user_reward:
  beta: 1.0
  lam: 0.5
  kappa: 0.6
  horizon: auto           # H_w over every map the agent acts on
  bounded: true
user:
  kind: random
  probability: 0.05
train:
  total_timesteps: 20000
  n_envs: 32
  checkpoint_every: 5000
  log_interval: 20
  progress_bar: false
  torch_threads: 1
  out: runs
evaluate:
  seeds: [0, 1, 2]
  eval_every: 5000
  success_threshold: 0.99
  tabular_alpha: 1.0
  tabular_epsilon: 0.3
  command_fit_steps: 200
  adapt_budget: 2000
  adapt_every: 100
  workers: 2
