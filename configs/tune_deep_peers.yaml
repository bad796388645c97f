# The deep methods under the tuning protocol of configs/tune_peers.yaml (ugrl tune-peers
# CONFIG --trials N --out DIR; docs/evaluation.md, "Tuning every method"): the same objective,
# the same trial count for every method, tuning maps and seeds disjoint from the evaluation
# ones. Sized for 2 shared cores: small hand-made maps (9 via points), one map to tune on and
# one to evaluate on, short runs, every deep method from scratch (no deep_pretrained), as
# configs/eval_deep_imitation.yaml. Findings and wall time: docs/results/tune_deep_peers.md.
tuning:
  maps:                  # the tuning map: not an evaluation map
    - label: u_turn
      map: {path: envs/maps/handmade/u_turn.txt}
  seeds: 3               # tuning seeds 1000..1002: none of them is an evaluation seed
  seed_offset: 1000
  episodes: 30
  command_episodes: 10
  users: [helpful, adversarial, conflicting, loop]
  loop_penalty: 1.0      # J = mean_u value kept - 1.0 x mean_u looping share + 1.0 x adherence(helpful)
  adherence_weight: 1.0
  study_prefix: tune-deep-peers
  sampler_seed: 0
  tradeoff_points: 0     # no trade-off sweep (TAMER's and dynamic advice's are tabular)
seeds: 10                # evaluation seeds 0..9
seed_offset: 0
episodes: 30             # deep runs: the 10 commanded, then episode_scale of the other 20
command_episodes: 10
workers: 2
backend: local
methods: [deep_ours, deep_unbounded, deep_tamer, deep_advise, deep_coach, deep_hg_dagger,
  deep_iwr]
users: [helpful, adversarial, conflicting, loop]
maps:                    # the evaluation map
  - label: loop_divider
    map: {path: envs/maps/handmade/loop_divider.txt}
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
  deep:
    epsilon: 0.3
    episode_scale: 0.3
    env: {max_via: 16, grid_size: 16, option_graph: true}
    agent:               # configs/eval_deep_imitation.yaml's agent, learning from the 100th option
      net_arch: [64]
      features_dim: 64
      graph_rounds: 0
      grid_encoder: false
      value_iteration: true
      learning_rate: 0.0005
      buffer_size: 20000
      learning_starts: 100 # a run executes 60-640 options: the critic learns within it
      batch_size: 64
      train_freq: 2
      target_update_interval: 50
user_reward:
  beta: 1.0
  lam: 0.5
  kappa: 0.6
  horizon: auto
  bounded: true
peers:                   # the defaults: the first trial of every study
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
