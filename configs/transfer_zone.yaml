# ugrl transfer with a zone: the user keeps the robot out of each map's zone (avoid_zone), on
# the zoned variants of the hand-made maps (envs/maps/zoned/, scripts/zoned_maps.py): ten
# guided maps in order, then five with no user (docs/guidance.md, "Guidance that carries over").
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
    command_targets: commanded   # as configs/transfer.yaml (docs/results/transfer_targets.md)
    agent: {learning_rate: 0.002, buffer_size: 20000, learning_starts: 50, batch_size: 32,
            train_freq: 1, target_update_interval: 50, features_dim: 32,
            value_iteration: true, graph_rounds: 0, grid_encoder: false}
    env: {max_via: 16, grid_size: 16, option_graph: true, option_paths: true}
user_reward: {beta: 1.0, lam: 0.5, kappa: 0.6, horizon: auto, bounded: true}
user: {kind: avoid_zone}
transfer:
  episodes_per_map: 15
  tabular_practice_episodes: 2000   # a fresh table learns the task first (its Q_T is exact
                                    # on every map and seed by 1500: docs/results/transfer.md)
  tabular_settle_episodes: 200      # then its Q_C settles on the commands, no user
  maps:
    - {path: envs/maps/zoned/cave.txt}
    - {path: envs/maps/zoned/courtyard.txt}
    - {path: envs/maps/zoned/offices.txt}
    - {path: envs/maps/zoned/open_hall.txt}
    - {path: envs/maps/zoned/pillar_field.txt}
    - {path: envs/maps/zoned/star.txt}
    - {path: envs/maps/zoned/two_wings.txt}
    - {path: envs/maps/zoned/corridor_side_rooms.txt}
    - {path: envs/maps/zoned/diagonal_walls.txt}
    - {path: envs/maps/zoned/long_corridor.txt}
  zero_shot_maps:
    - {path: envs/maps/zoned/irregular.txt}
    - {path: envs/maps/zoned/zigzag.txt}
    - {path: envs/maps/zoned/u_turn.txt}
    - {path: envs/maps/zoned/spiral.txt}
    - {path: envs/maps/zoned/loop_divider.txt}
  zero_shot_family:       # another family: the style generator, styles no map above has
                          # (scripts/held_out_maps.py)
    - {path: envs/maps/zoned_styled/blocks.txt}
    - {path: envs/maps/zoned_styled/serpentine.txt}
    - {path: envs/maps/zoned_styled/ring.txt}
    - {path: envs/maps/zoned_styled/cave_walk.txt}
    - {path: envs/maps/zoned_styled/spiral.txt}
