# Deep methods beside the tabular ones (ugrl evaluate configs/eval_deep_peers.yaml --out DIR):
# methods x users x maps x seeds on two hand-made maps that the deep agent never trained on.
# Every deep method starts from the weights of a `ugrl train configs/deep_generalise.yaml` run
# (36 generated maps of 12 styles; envs/maps/handmade was never among them) and then learns on
# the map with the user, as the tabular methods do from scratch. docs/evaluation.md, "Deep methods"
# (this grid before deep_coach joined: 384 runs, 28.5 min with 2 workers on 2 shared cores).
seeds: 3
seed_offset: 0
episodes: 100           # per run; the first command_episodes start at the map's start, user active
command_episodes: 20    # deep runs: these, then learner.deep.episode_scale of the other 80
workers: 2              # processes; results do not depend on it
backend: local
methods: [ours, unbounded, advise, tamer, hg_dagger, iwr, deep_ours, deep_unbounded, deep_tamer, deep_advise,
  deep_coach, deep_hg_dagger, deep_iwr]
users: [none, helpful, noisy, sparse, adversarial, random, conflicting, loop]
maps:
  - {label: cave, map: {path: envs/maps/handmade/cave.txt}}
  - {label: offices, map: {path: envs/maps/handmade/offices.txt}}
deep_pretrained: runs/deep_generalise/seed0
env:                     # as configs/eval_peers.yaml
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
  deep:
    epsilon: 0.3           # the deep methods' exploration while guided
    episode_scale: 0.3
    env: {max_via: 16, grid_size: 16, option_graph: true}   # the trained run's observation
    agent:                 # the trained run's architecture; guided fine-tuning settings
      net_arch: [64]
      features_dim: 64
      graph_rounds: 0
      grid_encoder: false
      value_iteration: true
      learning_rate: 0.0005
      buffer_size: 20000
      learning_starts: 64    # the agent is trained: learn from the first batch on
      batch_size: 64
      train_freq: 2
      target_update_interval: 50
user_reward:
  beta: 1.0
  lam: 0.5
  kappa: 0.6
  horizon: auto
  bounded: true
peers:
  unbounded_beta: 1.0
  advise_consistency: 0.8
  tamer_weight: 1.0
  tamer_decay: 0.999
  tamer_credit_window: 2.0
  deep_advise_temperature: 0.02
  deep_tamer_learning_rate: 0.001
  deep_tamer_gradient_steps: 4
  deep_tamer_batch_size: 32
  deep_coach_temperature: 0.02
  deep_coach_learning_rate: 0.1
  deep_coach_gradient_steps: 4
  deep_coach_batch_size: 32
  deep_coach_entropy: 0.01
  iwr_share: 0.5
  deep_imitation_temperature: 0.02
  deep_imitation_learning_rate: 0.01
  deep_imitation_gradient_steps: 8
