"""Config-driven training and evaluation of the deep options agent.

One module per concern, in the order of a CleanRL script: :mod:`.config` (the YAML schema)
-> :mod:`.build` (env, agent, user) -> :mod:`.training` with :mod:`.callbacks` and
:mod:`.checkpoint` -> :mod:`.rollouts` (greedy rollouts, statistics) -> :mod:`.evaluate`,
:mod:`.generalisation` and :mod:`.report`; :mod:`.commands` holds the CLI handlers.
"""

from ugrl.deep.build import horizon_of, make_agent, make_env, make_user, make_vec_env
from ugrl.deep.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from ugrl.deep.evaluate import evaluate_deep
from ugrl.deep.generalisation import one_command_generalisation, option_geometry
from ugrl.deep.rollouts import Curve, GreedyStats, evaluate_deep_agent, greedy_route
from ugrl.deep.run_config import DeepRunConfig, held_out_maps, load_deep_config, train_maps_of
from ugrl.deep.training import run_dir, train

__all__ = [
    "CheckpointError",
    "Curve",
    "DeepRunConfig",
    "GreedyStats",
    "evaluate_deep",
    "evaluate_deep_agent",
    "greedy_route",
    "held_out_maps",
    "horizon_of",
    "load_checkpoint",
    "load_deep_config",
    "make_agent",
    "make_env",
    "make_user",
    "make_vec_env",
    "one_command_generalisation",
    "option_geometry",
    "run_dir",
    "save_checkpoint",
    "train",
    "train_maps_of",
]
