# Paper section 4.2 (Figure 6): multi-level guidance of the walking robot Astro.
# `ugrl reproduce astro --config configs/astro.yaml --out results/astro`
seed: 0
map:
  name: astro             # envs/maps/astro.txt: a partition wall between the start and via-005
env:
  clearance: 1.0          # cells kept free around the robot (the safety supervisor)
  option_range: 30.0      # longest option path, in cells
  speed: 1.0              # cells per time unit: an option's duration is its path length
  goal_reward: 1.0
  max_options: 40
  random_start: true      # exploring starts while practising; runs are from the start
learner:
  gamma: 0.99             # per time unit; an option is discounted by gamma ** duration
  alpha: 1.0              # deterministic SMDP: a full step is exact
  epsilon: 0.3
  kind: tabular         # tabular | deep (`--learner deep` overrides): the deep options agent
  deep:                 # the deep agent's settings (read with kind: deep), trained online on this map
    epsilon: 0.3        # exploration while guided
    episode_scale: 0.3  # it runs 0.3 of each experiment's autonomous episodes (each update trains nets)
    agent: {learning_rate: 0.002, buffer_size: 20000, learning_starts: 100, batch_size: 32,
            train_freq: 1, target_update_interval: 50, features_dim: 32,
            value_iteration: true, graph_rounds: 0, grid_encoder: false}  # docs/learners.md
    env: {max_via: 12, grid_size: 16, option_graph: true}
user_reward:
  beta: 1.0
  lam: 0.5
  kappa: 0.6
  horizon: auto
  bounded: true
astro:
  practice_episodes: 100  # exploring episodes without a user before each repetition
  repetitions: 10         # guided repetitions after the paper's first run
  too_close:              # (from, to) pairs the user discourages: too close to the wall
    - [start, via-003]
  straight_tolerance: 0.5 # path distance (cells) beyond which the user flattens a curve
