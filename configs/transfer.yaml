# ugrl transfer: a user guides the robot over ten maps it never trained on, in order, then it
# runs with no user on five more (docs/guidance.md, "Guidance that carries over").
# The rule: the user dislikes the straight-line controller (prefer_primitive); other rules:
# scripts/bench_transfer.py --rules keep_clear prefer_primitive.
seed: 0
env:
  clearance: 1.0
  option_range: 30.0
  speed: 1.0
  goal_reward: 1.0
  max_options: 40
  random_start: true      # guided episodes start anywhere; routes are measured from every start
learner:
  gamma: 0.99
  alpha: 1.0
  epsilon: 0.3
  deep:
    epsilon: 0.3
    # a discourage fits its own option only, not +1/n on every other option of the state
    # (the other line options too): held-out disliked 0.088 -> 0.009 over the ceiling,
    # seeds 0-11 (docs/results/transfer_targets.md)
    command_targets: commanded
    agent: {learning_rate: 0.002, buffer_size: 20000, learning_starts: 50, batch_size: 32,
            train_freq: 1, target_update_interval: 50, features_dim: 32,
            value_iteration: true, graph_rounds: 0, grid_encoder: false}
    env: {max_via: 16, grid_size: 16, option_graph: true, option_paths: true}
user_reward: {beta: 1.0, lam: 0.5, kappa: 0.6, horizon: auto, bounded: true}
user: {kind: prefer_primitive, dislike: line}
transfer:
  episodes_per_map: 15
  tabular_practice_episodes: 2000   # a fresh table learns the task first (its Q_T is exact
                                    # on every map and seed by 1500: docs/results/transfer.md)
  tabular_settle_episodes: 200      # then its Q_C settles on the commands, no user
  maps:                   # hand-made (drawn without the generator) and generated, mixed
    - {path: envs/maps/handmade/cave.txt}
    - {generate: {size: 28, seed: 3}}
    - {path: envs/maps/handmade/courtyard.txt}
    - {path: envs/maps/handmade/offices.txt}
    - {generate: {size: 32, seed: 5}}
    - {path: envs/maps/handmade/open_hall.txt}
    - {path: envs/maps/handmade/pillar_field.txt}
    - {generate: {size: 36, seed: 7}}
    - {path: envs/maps/handmade/star.txt}
    - {path: envs/maps/handmade/two_wings.txt}
  zero_shot_maps:
    - {path: envs/maps/handmade/irregular.txt}
    - {path: envs/maps/handmade/zigzag.txt}
    - {path: envs/maps/handmade/u_turn.txt}
    - {generate: {size: 30, seed: 11}}
    - {generate: {size: 34, seed: 13}}
  zero_shot_family:       # another family: the style generator, styles no map above has
                          # (scripts/held_out_maps.py)
    - {path: envs/maps/styled/blocks.txt}
    - {path: envs/maps/styled/serpentine.txt}
    - {path: envs/maps/styled/ring.txt}
    - {path: envs/maps/styled/cave_walk.txt}
    - {path: envs/maps/styled/spiral.txt}
