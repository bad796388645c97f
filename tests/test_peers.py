"""The peer methods: interface, learning without users, loops under a commanded loop."""

from __future__ import annotations

import numpy as np
import pytest

from algos.bias import BiasTable
from algos.peers import (
    AdviseLearner,
    CoachLearner,
    DynamicAdviceLearner,
    HGDaggerLearner,
    IWRLearner,
    LookAheadAdviceLearner,
    PiesLearner,
    TamerRLLearner,
)
from algos.peers.bayesian_q import BayesianQ, NormalGammaPrior
from algos.peers.tamer import Technique, credit_weights
from algos.protocols import Learner, policy_table
from algos.tabular import SMDPQLearner
from algos.transition import Transition
from envs.smdp_values import greedy_rollout
from ugrl.config import RunConfig
from ugrl.evaluation.factories import end_training_session, make_learner
from ugrl.evaluation.runs import run_one
from ugrl.evaluation.schema import DEEP_METHODS, METHOD_TITLES, EvalConfig
from ugrl.experiments.common import build_setup

METHODS = [m for m in METHOD_TITLES if m not in DEEP_METHODS]  # deep: test_deep_peers.py


def _setup(seed: int = 0):
    config = EvalConfig()
    run = RunConfig(
        seed=seed,
        map=config.maps[0].map,
        env=config.env,
        learner=config.learner,
        user_reward=config.user_reward,
    )
    return config, build_setup(run)


@pytest.mark.parametrize("method", METHODS)
def test_every_method_is_a_learner(method: str) -> None:
    config, setup = _setup()
    learner = make_learner(method, setup, config.peers, seed=0)
    assert isinstance(learner, Learner)
    state = setup.model.start
    action = learner.act(state, setup.model.mask[state], explore=True)
    assert setup.model.mask[state, action]
    assert setup.model.mask[state, learner.greedy(state)]


def test_smdp_q_learner_satisfies_the_protocol() -> None:
    mask = np.ones((2, 2), dtype=bool)
    assert isinstance(SMDPQLearner(mask, gamma=0.9, alpha=0.5, epsilon=0.1), Learner)


@pytest.mark.parametrize("method", METHODS)
def test_each_method_learns_the_default_map_without_users(method: str) -> None:
    config = EvalConfig(episodes=150, command_episodes=0, seeds=1)
    result = run_one(config, 0, method, "none", seed=1)
    assert result["success"], result["route"]
    # BQL's posterior mean averages every target it has seen, the early bootstraps from
    # the prior too, so Advise's learner converges more slowly than alpha = 1 Q-learning
    assert result["value"] > (0.9 if method == "advise" else 0.95)
    assert not result["loops"]


def test_unbounded_loops_under_the_loop_user_and_ours_does_not() -> None:
    config = EvalConfig(episodes=120, command_episodes=40, seeds=1)
    ours = run_one(config, 0, "ours", "loop", seed=0)
    unbounded = run_one(config, 0, "unbounded", "loop", seed=0)
    assert unbounded["loops"] and not unbounded["success"]
    assert not ours["loops"] and ours["success"]
    assert ours["value"] >= ours["guarantee"]


def _transition(setup, state: int, action: int) -> Transition:
    model = setup.model
    nxt = int(model.next_state[state, action])
    return Transition(
        state,
        action,
        float(nxt == model.goal),
        float(model.duration[state, action]),
        nxt,
        model.mask[nxt],
        nxt == model.goal,
    )


def test_advise_feedback_follows_the_paper_formula() -> None:
    _, setup = _setup()
    bias = BiasTable(setup.model.mask)
    learner = AdviseLearner(setup.model.mask, bias, gamma=0.99, alpha=1.0, consistency=0.8)
    s = setup.model.start
    a, b = np.flatnonzero(setup.model.mask[s])[:2]
    bias.encourage(s, a)
    bias.encourage(s, a)
    bias.discourage(s, b)
    pi = learner.policy(s)
    # P_F(a) ∝ C^{D_a} (1-C)^{sum_{j!=a} D_j}: D_a = 2, D_b = -1.
    ratio = (0.8**2 * 0.2**-1) / (0.8**-1 * 0.2**2)
    assert pi[a] / pi[b] == pytest.approx(ratio)
    assert learner.greedy(s) == a


def test_lookahead_advice_is_policy_invariant_once_learned() -> None:
    """With a fixed potential, Q^ + Phi converges to the task Q*: the advice leaves the
    converged greedy policy task-optimal (Wiewiora et al. 2003)."""
    _, setup = _setup()
    model = setup.model
    bias = BiasTable(model.mask)
    rng = np.random.default_rng(0)
    for _ in range(30):
        s = int(rng.integers(model.n_states))
        options = np.flatnonzero(model.mask[s])
        if options.size:
            bias.encourage(s, int(rng.choice(options)))
    learner = LookAheadAdviceLearner(model.mask, bias, gamma=0.99, alpha=1.0, epsilon=1.0)
    for _ in range(60):  # sweeps over every option: deterministic, alpha = 1
        for s in range(model.n_states):
            for a in np.flatnonzero(model.mask[s]):
                learner.update(_transition(setup, s, int(a)))
    scores = np.array([learner.scores(s) for s in range(model.n_states)])
    assert np.allclose(np.where(model.mask, scores, 0.0), setup.optimal_q_task, atol=1e-9)


def test_dynamic_advice_shaping_tracks_the_advice_reward() -> None:
    """F equals R_dag in expectation once Phi has converged (Harutyunyan et al. 2015): on a
    self-consistent sweep, Phi approaches -Q^{R_dag}."""
    _, setup = _setup()
    model = setup.model
    bias = BiasTable(model.mask)
    s = model.start
    a = int(np.flatnonzero(model.mask[s])[0])
    bias.encourage(s, a)
    learner = DynamicAdviceLearner(
        model.mask, bias, gamma=0.99, alpha=1.0, epsilon=0.0, alpha_phi=1.0
    )
    shaping = [learner.update(_transition(setup, s, a)) for _ in range(3)]
    assert learner.phi[s, a] < 0
    assert shaping[-1] != 0.0


def _chain_transition(state: int, action: int, reward: float, nxt: int, done: bool) -> Transition:
    return Transition(state, action, reward, 2.0, nxt, np.array([True, True]), done)


def test_bql_moment_update_follows_dearden() -> None:
    """One terminal and one bootstrapped update against the normal-gamma formulas."""
    prior = NormalGammaPrior(mu0=0.0, lam=1.0, alpha=2.0, beta=0.1)
    bql = BayesianQ(np.ones((2, 2), dtype=bool), prior)
    gamma, d = 0.9, 0.9**2
    bql.update(_chain_transition(1, 0, 1.0, 1, True), gamma)
    m1 = d * 1.0  # terminal: the return is d r, no variance
    assert bql.mean[1, 0] == pytest.approx(m1 / 2)
    assert (bql.lam[1, 0], bql.alpha[1, 0]) == (2.0, 2.5)
    assert bql.beta[1, 0] == pytest.approx(0.1 + m1**2 / 4)
    bql.update(_chain_transition(0, 1, 0.0, 1, False), gamma)
    e1 = m1 / 2
    e2 = 3 / 2 * (0.1 + m1**2 / 4) / 1.5 + e1**2
    b1, b2 = d * e1, d * d * e2
    assert bql.mean[0, 1] == pytest.approx(b1 / 2)
    assert bql.beta[0, 1] == pytest.approx(0.1 + (b2 - b1**2) / 2 + b1**2 / 4)


def test_bql_planned_backup_re_evaluates_the_counted_evidence() -> None:
    """Two real returns from (0, 0), one into each successor; a planned backup over both
    outcomes re-evaluates them at the successors' current means and adds no sample."""
    bql = BayesianQ(np.ones((3, 2), dtype=bool))
    gamma, d = 0.9, 0.9**2
    to1 = Transition(0, 0, 0.0, 2.0, 1, np.array([True, True]), False)
    to2 = to1._replace(next_state=2)
    bql.update(to1, gamma)
    bql.update(to2, gamma)
    counts = [bql.lam.copy(), bql.alpha.copy(), bql.beta.copy()]
    bql.mean[1], bql.mean[2] = [0.2, 0.5], [0.4, 0.1]  # the successors' values moved since
    bql.planned_update([(0.5, to1), (0.5, to2)], gamma)
    # (lam_prior mu_prior + n E[M1]) / lam: n = 2 real returns, E[M1] = d (0.5 + 0.4) / 2
    assert bql.mean[0, 0] == pytest.approx(2 * d * 0.45 / 3)
    for before, after in zip(counts, [bql.lam, bql.alpha, bql.beta], strict=True):
        np.testing.assert_array_equal(after, before)


def test_bql_mean_converges_on_a_deterministic_chain() -> None:
    bql = BayesianQ(np.ones((2, 2), dtype=bool))
    for _ in range(400):
        bql.update(_chain_transition(1, 0, 1.0, 1, True), 0.9)
        bql.update(_chain_transition(0, 0, 0.0, 1, False), 0.9)
    assert bql.mean[1, 0] == pytest.approx(0.81, abs=5e-3)
    # the mean averages every target, early bootstraps from the prior too: it lags a little
    assert bql.mean[0, 0] == pytest.approx(0.81**2, abs=2e-2)
    _, var = bql.mean_variance(0)
    assert var[0] < var[1]  # the visited option is the better known


def test_bql_probability_of_optimality() -> None:
    """Uniform when nothing is known; matches a Monte Carlo estimate otherwise."""
    mask = np.ones((1, 3), dtype=bool)
    bql = BayesianQ(mask)
    assert np.exp(bql.log_prob_optimal(0)) == pytest.approx(np.full(3, 1 / 3))
    bql.mean[0] = [0.5, 0.45, 0.0]
    bql.lam[0] = [20.0, 5.0, 50.0]
    bql._log_p.clear()
    p = np.exp(bql.log_prob_optimal(0))
    mean, var = bql.mean_variance(0)
    rng = np.random.default_rng(0)
    draws = rng.normal(mean, np.sqrt(var), size=(200_000, 3))
    empirical = np.bincount(draws.argmax(axis=1), minlength=3) / len(draws)
    assert p.sum() == pytest.approx(1.0)
    assert p == pytest.approx(empirical, abs=5e-3)


def test_advise_acts_on_the_product_of_bql_and_feedback() -> None:
    _, setup = _setup()
    model = setup.model
    bias = BiasTable(model.mask)
    learner = AdviseLearner(model.mask, bias, gamma=0.99, alpha=1.0)
    s = model.start
    for _ in range(5):
        for a in np.flatnonzero(model.mask[s]):
            learner.update(_transition(setup, s, int(a)))
    a, b = np.flatnonzero(model.mask[s])[:2]
    before = learner.policy(s)
    bias.encourage(s, b)
    after = learner.policy(s)
    log_pq = learner.bql.log_prob_optimal(s)
    ratio = np.exp(log_pq[b] - log_pq[a]) * (0.8 / 0.2)  # P_F(b)/P_F(a) = C/(1-C)
    assert after[b] / after[a] == pytest.approx(ratio)
    assert after[b] / after[a] == pytest.approx(4 * before[b] / before[a])


def test_tamer_credit_is_the_uniform_delay_density() -> None:
    assert credit_weights(2.0) == pytest.approx([0.5, 0.5])
    assert credit_weights(1.5) == pytest.approx([2 / 3, 1 / 3])
    assert credit_weights(1.0) == pytest.approx([1.0])
    with pytest.raises(ValueError, match="credit window"):
        credit_weights(0.0)


def _tamer(
    setup, technique: Technique = "action_biasing", **kwargs
) -> tuple[TamerRLLearner, BiasTable]:
    bias = BiasTable(setup.model.mask)
    learner = TamerRLLearner(
        setup.model.mask, bias, gamma=0.99, alpha=1.0, epsilon=0.0, technique=technique, **kwargs
    )
    return learner, bias


def test_tamer_credits_the_labelled_option_and_the_one_before() -> None:
    _, setup = _setup()
    model = setup.model
    learner, bias = _tamer(setup, alpha_h=0.5, credit_window=2.0)
    s0 = model.start
    a0 = int(np.flatnonzero(model.mask[s0])[0])
    learner.update(_transition(setup, s0, a0))
    s1 = int(model.next_state[s0, a0])
    a1 = int(np.flatnonzero(model.mask[s1])[-1])
    bias.encourage(s1, a1)  # the command comes before its option runs, as in the loop
    learner.update(_transition(setup, s1, a1))
    assert learner.h[s1, a1] == pytest.approx(0.25)  # alpha_h * c_0 * (1 - 0)
    assert learner.h[s0, a0] == pytest.approx(0.25)  # alpha_h * c_1 * (1 - 0)
    assert learner.act(s1) == a1  # the session acts greedily on H


def test_tamer_freezes_h_after_the_session_and_anneals_beta() -> None:
    _, setup = _setup()
    model = setup.model
    learner, bias = _tamer(setup, decay=0.9, credit_window=1.0)
    s = model.start
    a = int(np.flatnonzero(model.mask[s])[-1])
    bias.encourage(s, a)
    end_training_session(learner)
    assert learner.h[s, a] == pytest.approx(0.5)
    assert learner.weight == pytest.approx(1.0)
    bias.encourage(s, a)
    learner.update(_transition(setup, s, a))
    assert learner.h[s, a] == pytest.approx(0.5)  # later labels are ignored
    assert learner.weight == pytest.approx(0.9)
    assert learner.greedy(s) == a  # Q + beta H: the bias outweighs the untrained Q


def test_tamer_control_sharing_follows_h_with_probability_min_beta_1() -> None:
    _, setup = _setup()
    model = setup.model
    s = model.start
    options = np.flatnonzero(model.mask[s])
    learner, bias = _tamer(setup, "control_sharing", weight=0.3, credit_window=1.0)
    bias.discourage(s, int(options[0]))
    end_training_session(learner)
    learner.q[s, options[0]] = 1.0  # Q wants the discouraged option, H does not
    picks = [learner.act(s) for _ in range(2000)]
    assert np.mean([p != options[0] for p in picks]) == pytest.approx(0.3, abs=0.04)
    assert learner.greedy(s) == options[0]  # H has fewer than half the choices


def test_tamer_reward_shaping_adds_beta_h_to_the_target() -> None:
    _, setup = _setup()
    model = setup.model
    learner, bias = _tamer(setup, "reward_shaping", credit_window=1.0)
    s = model.start
    a = int(np.flatnonzero(model.mask[s])[0])
    bias.encourage(s, a)
    end_training_session(learner)
    t = _transition(setup, s, a)
    used = learner.update(t)
    assert used == pytest.approx(0.5)
    expected = 0.99**t.duration * t.reward + used
    assert learner.q[s, a] == pytest.approx(expected)


def test_the_harness_ends_tamers_session_after_the_commanded_episodes(monkeypatch) -> None:
    import ugrl.evaluation.runs as runs

    made: list[Learner] = []
    real = runs.make_learner

    def capture(*args, **kwargs):
        learner = real(*args, **kwargs)
        made.append(learner)
        return learner

    monkeypatch.setattr(runs, "make_learner", capture)
    config = EvalConfig(episodes=6, command_episodes=3, seeds=1)
    run_one(config, 0, "tamer_control", "helpful", seed=0)
    (learner,) = made
    assert isinstance(learner, TamerRLLearner)
    assert not learner.in_session
    assert learner.h.max() > 0  # the helpful user's commands were learned in the session
    assert 0 < learner._session_end < learner.updates


def test_end_training_session_is_a_no_op_for_other_learners() -> None:
    config, setup = _setup()
    learner = make_learner("ours", setup, config.peers, seed=0)
    end_training_session(learner)
    assert isinstance(learner, Learner)


def test_policy_table_reproduces_greedy() -> None:
    _, setup = _setup()
    table = policy_table(setup.learner)
    rollout = greedy_rollout(setup.model, table, setup.model.start, 0.99)
    direct = greedy_rollout(setup.model, setup.learner.q_comp, setup.model.start, 0.99)
    assert rollout.states == direct.states


# --- the tiny model of the hand computations below ---------------------------------------
# Two states, three options; every option of state 0 leads to state 1 in 2 time units with
# no reward (gamma**tau = 0.81), and state 1 offers options 0 and 1.
TINY_MASK = np.array([[True, True, True], [True, True, False]])
TINY_DISCOUNT = 0.9**2


def _tiny(action: int, state: int = 0, reward: float = 0.0) -> Transition:
    return Transition(state, action, reward, 2.0, 1, TINY_MASK[1], False)


def test_hg_dagger_imitates_the_majority_label_else_q_learning() -> None:
    bias = BiasTable(TINY_MASK)
    learner = HGDaggerLearner(TINY_MASK, bias, gamma=0.9, alpha=0.5, epsilon=1.0)
    learner.q = np.array([[0.0, 0.2, 0.5], [0.4, 0.1, 0.0]])
    for a in (1, 1, 2):
        bias.encourage(0, a)
    bias.discourage(0, 1)  # a veto withdraws one label: n_D(0, .) = [0, 1, 1]
    assert list(learner.labels(0)) == [0, 1, 1]
    assert learner.greedy(0) == 2  # the tie of labels goes to Q
    assert {learner.act(0) for _ in range(20)} == {2}  # pi_N, even with epsilon = 1
    assert learner.act(0, np.array([True, True, False])) == 1  # 2 vetoed: the other label
    assert learner.greedy(1) == 0  # no label in state 1: argmax Q
    # the task table is SMDP Q-learning: Q += alpha (g r + g max Q(s',.) - Q), g = 0.9**2
    learner.update(_tiny(2, reward=1.0))
    assert learner.q[0, 2] == pytest.approx(0.5 + 0.5 * (TINY_DISCOUNT * (1.0 + 0.4) - 0.5))


def test_iwr_reweights_intervention_samples_against_the_robots_own() -> None:
    bias = BiasTable(TINY_MASK)
    learner = IWRLearner(TINY_MASK, bias, gamma=0.9, alpha=1.0, epsilon=0.0, share=0.5)
    for _ in range(3):
        learner.update(_tiny(0))  # the robot's own option, the person watching: D_nI
    learner.update(Transition(1, 0, 1.0, 1.0, 1, TINY_MASK[1], True))  # D_nI
    bias.encourage(0, 1)  # a command made option 1 run: D_I
    learner.update(_tiny(1))
    assert learner.n_intervention[0].tolist() == [0, 1, 0]
    assert learner.n_robot.tolist() == [[3, 0, 0], [1, 0, 0]]
    # W(0, .) = 1/2 n_I / |D_I| + 1/2 n_nI / |D_nI| = [1/2 * 3/4, 1/2 * 1/1, 0]
    assert learner.weights(0) == pytest.approx([0.375, 0.5, 0.0])
    assert learner.greedy(0) == 1  # one correction outweighs three of the robot's own
    assert learner.greedy(1) == int(np.argmax(learner.q[1, :2]))  # no intervention: Q
    learner.end_training_session()
    learner.update(_tiny(0))  # nobody watches now: no sample
    assert learner.n_robot[0, 0] == 3


def test_coach_steps_the_actor_with_feedback_as_the_advantage() -> None:
    bias = BiasTable(TINY_MASK)
    learner = CoachLearner(TINY_MASK, bias, gamma=0.9, alpha=1.0, epsilon=0.0, alpha_theta=0.5)
    # a command of option 1: theta += 0.5 * (+1) * (e_1 - pi), pi uniform over 3 options
    bias.encourage(0, 1)
    assert learner.update(_tiny(1)) == 1.0
    theta = 0.5 * (np.array([0.0, 1.0, 0.0]) - 1 / 3)
    assert learner.theta[0] == pytest.approx(theta)
    # a veto of option 1, read at the choice made in its place: f = -1
    bias.discourage(0, 1)
    learner.act(0, np.array([True, False, True]))
    pi = np.exp(theta) / np.exp(theta).sum()
    theta = theta - 0.5 * (np.array([0.0, 1.0, 0.0]) - pi)
    assert learner.theta[0] == pytest.approx(theta)
    # no feedback: the critic's SMDP Q-learning step, then A = Q(s,a) - pi . Q(s,.)
    learner.q[1] = [0.5, 0.2, 0.0]
    advantage = learner.update(_tiny(2, reward=1.0))
    q0 = np.array([0.0, 0.0, TINY_DISCOUNT * (1.0 + 0.5)])  # Q(0, 1) learnt when Q(1) was 0
    assert learner.q[0] == pytest.approx(q0)
    pi = np.exp(theta) / np.exp(theta).sum()
    assert advantage == pytest.approx(q0[2] - pi @ q0)
    theta = theta + 0.5 * advantage * (np.array([0.0, 0.0, 1.0]) - pi)
    assert learner.theta[0] == pytest.approx(theta)
    assert learner.theta[1].tolist() == [0.0, 0.0, 0.0]


def test_pies_shapes_action_selection_only_and_anneals_to_the_task_policy() -> None:
    bias = BiasTable(TINY_MASK)
    bias.encourage(0, 1)  # bias(0, .) = [-1/3, 2/3, -1/3]
    learner = PiesLearner(
        TINY_MASK, bias, gamma=0.9, alpha=1.0, epsilon=0.0, alpha_phi=0.5, xi0=1.0, anneal=4
    )
    assert learner.update(_tiny(1)) == pytest.approx(2 / 3)  # R_dag = scale * bias
    # Phi += 0.5 (R_dag + g Phi(s', a') - Phi) with Phi = 0 before; Q learns no advice
    assert learner.phi[0, 1] == pytest.approx(0.5 * 2 / 3)
    assert learner.q[0, 1] == 0.0
    assert learner.xi == pytest.approx(0.75)  # xi_0 (1 - t / C), t = 1, C = 4
    assert learner.greedy(0) == 1  # Q ties at 0: Phi decides
    learner.update(_tiny(0, reward=1.0))
    assert learner.q[0, 0] == pytest.approx(TINY_DISCOUNT)
    assert learner.phi[0, 0] == pytest.approx(0.5 * (-1 / 3 + TINY_DISCOUNT * 0.0))
    assert learner.scores(0) == pytest.approx(learner.q[0] + 0.5 * learner.phi[0])
    for _ in range(2):
        learner.update(_tiny(1))
    assert learner.xi == 0.0  # after C options only the task values choose
    assert learner.scores(0).tolist() == learner.q[0].tolist()
    assert learner.greedy(0) == 0
