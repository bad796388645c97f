"""The learner of each grid method and the simulated user of each user column."""

from __future__ import annotations

from collections.abc import Container, Mapping, Sequence
from typing import TYPE_CHECKING, Any, get_args

import numpy as np

from algos.learned_horizon import LearnedHorizonLearner
from algos.peers import (
    AdviseLearner,
    CoachLearner,
    DynamicAdviceLearner,
    HGDaggerLearner,
    IWRLearner,
    LookAheadAdviceLearner,
    PiesLearner,
    TamerRLLearner,
    plain_q_learner,
    unbounded_bias_learner,
)
from algos.protocols import Learner
from algos.tabular import MaskedEpsilonGreedy
from envs.simulated_users import (
    AdversarialUser,
    ConflictingUser,
    HelpfulUser,
    NoisyUser,
    SparseUser,
)
from envs.users import ActiveIn, LoopCommander, NoUser, RandomContradictoryUser, User
from ugrl.config import (
    GuidedUserConfig,
)
from ugrl.evaluation.schema import (
    DEEP_METHODS,
    METHOD_TITLES,
    TAMER_TECHNIQUES,
    PeerParams,
    UserName,
    UserParams,
    split_method,
)
from ugrl.experiments.common import Setup

if TYPE_CHECKING:  # the deep stack imports torch: only runs with a deep method load it
    from algos.deep.guided_agent import DeepLearner


def make_learner(method: str, setup: Setup, peers: PeerParams, seed: int) -> Learner:
    """The learner of ``method`` on ``setup``'s mask and bias table; ``<method>+ps`` plans
    ``setup.config.learner.planning`` backups per option with the same planner for every
    method (``ours`` is ``setup.learner``, built with that setting). A deep method needs a
    deep ``setup``."""
    base, planned = split_method(method)
    if base in DEEP_METHODS:
        return make_deep_learner(base, setup, peers, seed)
    learner = _make_one_step(base, setup, peers, seed)
    if planned and isinstance(learner, MaskedEpsilonGreedy) and learner.planner is None:
        budget = setup.config.learner.planning
        if budget < 1:
            raise ValueError(f"{method} needs learner.planning >= 1, got {budget}")
        learner.enable_planning(budget)
    return learner


def _make_one_step(method: str, setup: Setup, peers: PeerParams, seed: int) -> Learner:
    mask, bias, cfg = setup.model.mask, setup.bias, setup.config.learner
    g, al, ep = cfg.gamma, cfg.alpha, cfg.epsilon
    if method in ("ours", "ours_exact_h"):  # run_traced sets the latter's horizon
        return setup.learner
    if method == "q_learning":
        return plain_q_learner(mask, gamma=g, alpha=al, epsilon=ep, seed=seed)
    if method == "unbounded":
        return unbounded_bias_learner(
            mask, bias, beta=peers.unbounded_beta, gamma=g, alpha=al, epsilon=ep, seed=seed
        )
    if method == "advise":
        return AdviseLearner(
            mask,
            bias,
            consistency=peers.advise_consistency,
            gamma=g,
            alpha=al,
            epsilon=ep,
            seed=seed,
        )
    if method == "lookahead":
        return LookAheadAdviceLearner(
            mask, bias, scale=peers.lookahead_scale, gamma=g, alpha=al, epsilon=ep, seed=seed
        )
    if method == "dynamic":
        return DynamicAdviceLearner(
            mask,
            bias,
            scale=peers.dynamic_scale,
            alpha_phi=peers.dynamic_alpha_phi,
            gamma=g,
            alpha=al,
            epsilon=ep,
            seed=seed,
        )
    if method == "hg_dagger":
        return HGDaggerLearner(mask, bias, gamma=g, alpha=al, epsilon=ep, seed=seed)
    if method == "iwr":
        return IWRLearner(
            mask, bias, share=peers.iwr_share, gamma=g, alpha=al, epsilon=ep, seed=seed
        )
    if method == "coach":
        return CoachLearner(
            mask,
            bias,
            alpha_theta=peers.coach_alpha_theta,
            gamma=g,
            alpha=al,
            epsilon=ep,
            seed=seed,
        )
    if method == "pies":
        return PiesLearner(
            mask,
            bias,
            scale=peers.pies_scale,
            alpha_phi=peers.pies_alpha_phi,
            xi0=peers.pies_xi,
            anneal=peers.pies_anneal,
            gamma=g,
            alpha=al,
            epsilon=ep,
            seed=seed,
        )
    if method in TAMER_TECHNIQUES:
        return TamerRLLearner(
            mask,
            bias,
            weight=peers.tamer_weight,
            decay=peers.tamer_decay,
            alpha_h=peers.tamer_alpha_h,
            gamma=g,
            alpha=al,
            epsilon=ep,
            seed=seed,
            technique=TAMER_TECHNIQUES[method],
            credit_window=peers.tamer_credit_window,
        )
    raise ValueError(f"unknown method {method!r}; known: {', '.join(METHOD_TITLES)}")


def make_deep_learner(method: str, setup: Setup, peers: PeerParams, seed: int) -> DeepLearner:
    """The learner of a deep ``method`` on ``setup``'s deep agent (``learner.kind: deep``; for
    ``deep_unbounded`` built with ``user_reward.bounded: false``): ours is that learner, a
    peer wraps the same agent."""
    from algos.deep.guided_agent import DeepLearner
    from algos.deep.peers import (
        DeepAdviseLearner,
        DeepCoachLearner,
        DeepHGDaggerLearner,
        DeepIWRLearner,
        DeepTamerLearner,
    )

    built = setup.learner
    if not isinstance(built, DeepLearner):
        raise ValueError(f"{method} needs a deep setup (learner.kind: deep), got {setup.kind}")
    if method in ("deep_ours", "deep_unbounded"):
        return built
    agent, encoded = built.agent, built.encoded_model()
    epsilon = setup.config.learner.deep.epsilon
    if method == "deep_tamer":
        return DeepTamerLearner(
            agent,
            encoded,
            epsilon,
            seed,
            weight=peers.tamer_weight,
            decay=peers.tamer_decay,
            credit_window=peers.tamer_credit_window,
            learning_rate=peers.deep_tamer_learning_rate,
            gradient_steps=peers.deep_tamer_gradient_steps,
            batch_size=peers.deep_tamer_batch_size,
        )
    if method == "deep_advise":
        return DeepAdviseLearner(
            agent,
            encoded,
            epsilon,
            seed,
            consistency=peers.advise_consistency,
            temperature=peers.deep_advise_temperature,
        )
    if method == "deep_coach":
        return DeepCoachLearner(
            agent,
            encoded,
            epsilon,
            seed,
            temperature=peers.deep_coach_temperature,
            learning_rate=peers.deep_coach_learning_rate,
            gradient_steps=peers.deep_coach_gradient_steps,
            batch_size=peers.deep_coach_batch_size,
            entropy=peers.deep_coach_entropy,
        )
    imitation: dict[str, Any] = {
        "temperature": peers.deep_imitation_temperature,
        "learning_rate": peers.deep_imitation_learning_rate,
        "gradient_steps": peers.deep_imitation_gradient_steps,
    }
    if method == "deep_hg_dagger":
        return DeepHGDaggerLearner(agent, encoded, epsilon, seed, **imitation)
    if method == "deep_iwr":
        return DeepIWRLearner(agent, encoded, epsilon, seed, share=peers.iwr_share, **imitation)
    raise ValueError(f"unknown deep method {method!r}; known: {', '.join(DEEP_METHODS)}")


def final_horizon(learner: Learner, setup: Setup) -> float:
    """The ``H`` of ``learner``'s bounds at the end of its run: the setup's, or the estimate
    a learner with a learned horizon reached (:mod:`algos.learned_horizon`)."""
    if isinstance(learner, LearnedHorizonLearner):
        return learner.horizon_estimate.horizon
    return setup.bounds.horizon


def end_training_session(learner: Learner) -> None:
    """Tell a learner whose protocol has a training session (TAMER+RL: ``H`` is learned
    first; IWR: the person watches) that the person's commands are over; a no-op for every
    other learner."""
    hook = getattr(learner, "end_training_session", None)
    if callable(hook):
        hook()


def make_user(
    name: str,
    targets: dict[str, Any],
    episodes: Container[int],
    params: UserParams,
    seed: int,
    custom: Mapping[str, GuidedUserConfig] | None = None,
) -> User:
    """A simulated user by name (a built-in one, or a label of ``custom``), active in
    ``episodes``, with its own seeded generator."""
    a, b = targets["loop"]
    if custom is not None and name in custom:
        return ActiveIn(custom[name].build(seed), episodes)
    if name == "none":
        return NoUser()
    if name == "helpful":
        return HelpfulUser(targets["preferred"], episodes)
    if name == "noisy":
        return NoisyUser(targets["preferred"], episodes, params.noisy_error, seed)
    if name == "sparse":
        return SparseUser(targets["preferred"], episodes, params.sparse_rate, seed)
    if name == "conflicting":
        return ConflictingUser(targets["conflicting"], episodes)
    if name == "adversarial":
        return AdversarialUser(a, b, episodes)
    if name == "loop":
        return LoopCommander(a, b, params.loop_laps, episodes)
    if name == "random":
        return ActiveIn(RandomContradictoryUser(params.random_probability, seed), episodes)
    raise ValueError(f"unknown user {name!r}")


def user_seed(seed: int, map_index: int, user: str, custom: Sequence[str] = ()) -> int:
    """The seed of a user column's generator in one run: the same for every method."""
    names = [*get_args(UserName), *custom]
    return int(np.random.SeedSequence([seed, map_index, names.index(user)]).generate_state(1)[0])
