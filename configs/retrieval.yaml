# Paper section 4.3: medicine retrieval on the bundled default map, in PyBullet (headless).
# The patient is at the start; the basket of medicine lies near via-005 (in the kitchen).
seed: 0
map:
  name: default
env:
  clearance: 1.0        # cells kept free around the robot (the safety supervisor)
  option_range: 30.0    # longest option path, in cells
  speed: 1.0            # cells per time unit: durations are in cells at the robot's nominal speed
  goal_reward: 1.0      # goal-only: arriving at the start with the basket held
learner:
  gamma: 0.99           # per time unit; an option is discounted by gamma ** duration
  alpha: 1.0            # the task model is deterministic: a full step is exact
  epsilon: 0.3
  kind: tabular         # or deep (--learner deep): the SB3 options agent, envs/deep_retrieval.py
retrieval:
  object_via: via-005
  train_episodes: 300   # tabular episodes on the task model (no physics)
  deep_episodes: 200    # the deep agent's episodes on the task model, from random task states
  physical_episodes: 1  # greedy episodes executed in PyBullet; the last one is reported
  camera_size: 128      # head camera, square, pixels (the detector is calibrated at 128)
  basket_distance: [0.35, 0.7]  # metres from via-005, any bearing, random yaw
  distractors: 2        # red/violet/orange/... objects the detector must ignore
  basket_size: [0.12, 0.12, 0.08]  # outer width, depth, height, m (ugrl calibrate-basket)
  camera_depth: true    # the head camera gives depth; false: range from the basket's size
  camera_white_balance: [1.0, 1.0, 1.0]  # R, G, B gains of a real camera (ugrl calibrate-basket); renders need none
  max_options: 40
  physical_alpha: 0.2   # learning rate on physical outcomes (a failed pickup lowers, not erases)
  success_seeds: 20
  strip_frames: 6
