"""Peer methods for user advice, each behind the :class:`algos.protocols.Learner` interface.

Every peer reads user commands only from the :class:`algos.bias.BiasTable` (its integer
net command counts ``Delta(s, a)`` or the zero-sum bias derived from them) and from the
options the commands make the robot execute, exactly like our bounded learner, so all
methods run in the same harness on the same maps, seeds and users.

| module | method | paper |
|---|---|---|
| ``q_learning`` | SMDP Q-learning, no user input | Watkins 1989; Bradtke & Duff 1995 |
| ``unbounded`` | bias reward without the clamp | the paper's naive variant |
| ``advise`` | policy shaping "Advise" on Bayesian Q-learning | Griffith et al. 2013 |
| ``lookahead`` | look-ahead potential-based advice | Wiewiora et al. 2003 |
| ``dynamic_advice`` | dynamic potential-based advice | Harutyunyan et al. 2015 |
| ``tamer`` | TAMER+RL: ``H`` learned first, then combined with Q | Knox & Stone 2010 |
| ``hg_dagger`` | HG-DAgger: imitate the expert's labels from interventions | Kelly et al. 2019 |
| ``iwr`` | Intervention Weighted Regression | Mandlekar et al. 2020; Spencer et al. 2020 |
| ``coach`` | COACH: feedback as the actor-critic's advantage | MacGlashan et al. 2017 |
| ``pies`` | Policy Invariant Explicit Shaping | Behboudian et al. 2020 |
"""

from algos.peers.advise import AdviseLearner
from algos.peers.base import TabularPeer
from algos.peers.coach import CoachLearner
from algos.peers.dynamic_advice import DynamicAdviceLearner
from algos.peers.hg_dagger import HGDaggerLearner
from algos.peers.iwr import IWRLearner
from algos.peers.lookahead import LookAheadAdviceLearner
from algos.peers.pies import PiesLearner
from algos.peers.q_learning import plain_q_learner
from algos.peers.tamer import TamerActionBiasLearner, TamerRLLearner
from algos.peers.unbounded import unbounded_bias_learner

__all__ = [
    "AdviseLearner",
    "CoachLearner",
    "DynamicAdviceLearner",
    "HGDaggerLearner",
    "IWRLearner",
    "LookAheadAdviceLearner",
    "PiesLearner",
    "TabularPeer",
    "TamerActionBiasLearner",
    "TamerRLLearner",
    "plain_q_learner",
    "unbounded_bias_learner",
]
