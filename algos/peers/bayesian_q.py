"""Bayesian Q-learning (Dearden, Friedman & Russell 1998, "Bayesian Q-learning", AAAI),
in its SMDP form, with moment updating: the learner of Advise (Griffith et al. 2013).

Each option's discounted return ``R(s,a)`` is modelled as normal with unknown mean ``mu``
and precision ``tau``, under a normal-gamma posterior ``NG(mu0, lam, alpha, beta)``:
``E[mu] = mu0``, ``Var[mu] = beta / (lam (alpha - 1))``, and ``E[R] = mu0``,
``E[R**2] = (lam + 1) / lam * beta / (alpha - 1) + mu0**2`` (for ``alpha > 1``).

Moment updating (Dearden et al. 1998, "moment updating"): after option ``a`` of duration
``tau`` from ``s`` ends in ``s'`` with task reward ``r``, with ``d = gamma**tau`` and ``a*``
the option of ``s'`` with the largest ``E[mu]``, the return ``d r + d R(s', a*)`` has moments

    M1 = d r + d E[R(s',a*)],   M2 = (d r)**2 + 2 d**2 r E[R(s',a*)] + d**2 E[R(s',a*)**2]

(``M1 = d r``, ``M2 = (d r)**2`` at the goal), and the posterior of ``(s,a)`` is updated as
if one sample with these moments had been seen:

    mu0' = (lam mu0 + M1) / (lam + 1),   lam' = lam + 1,   alpha' = alpha + 1/2,
    beta' = beta + (M2 - M1**2) / 2 + lam (M1 - mu0)**2 / (2 (lam + 1)).

Planned backups (prioritised sweeping, :mod:`algos.planning`) are not samples:
:meth:`BayesianQ.planned_update` moves ``mu0`` only, see there.

:meth:`BayesianQ.log_prob_optimal` is ``log P_Q(a|s)``, ``P_Q(a|s)`` the posterior probability
that ``a`` has the largest mean return in ``s``, ``P(mu_a > mu_b, b != a)``. The marginal of each
``mu`` is Student t with ``2 alpha`` degrees of freedom; it is approximated by the normal of
the same mean and variance (``alpha`` grows by 1/2 per update, so after a few dozen updates
of an option the two agree closely), and the probability is computed deterministically by
Gauss-Hermite quadrature over ``mu_a``, in log space so that tiny probabilities keep their
ratios: ``log P_Q(a) = log E_{x ~ N(m_a, v_a)} prod_{b != a} Phi((x - m_b) / sqrt(v_b))``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.special import log_ndtr

from algos.transition import Transition

_NODES, _WEIGHTS = np.polynomial.hermite_e.hermegauss(32)
"""Probabilists' Gauss-Hermite rule: ``E_{z~N(0,1)} f(z) ~ sum_k w_k f(z_k) / sqrt(2 pi)``."""
_LOG_WEIGHTS = np.log(_WEIGHTS / math.sqrt(2.0 * math.pi))


@dataclass(frozen=True)
class NormalGammaPrior:
    """The prior ``NG(mu0, lam, alpha, beta)`` of every option's return.

    ``mu0 = 0`` is the value of an option before any evidence; ``lam = 1`` weighs the prior
    like one sample; ``alpha = 2`` keeps ``E[R**2]`` finite; ``beta = 0.1`` gives the prior
    mean a standard deviation of 0.32, the scale of task values in ``[0, R]`` with ``R = 1``.
    """

    mu0: float = 0.0
    lam: float = 1.0
    alpha: float = 2.0
    beta: float = 0.1

    def __post_init__(self) -> None:
        if self.lam <= 0 or self.alpha <= 1 or self.beta <= 0:
            raise ValueError(
                "normal-gamma prior needs lam > 0, alpha > 1, beta > 0; "
                f"got lam={self.lam}, alpha={self.alpha}, beta={self.beta}"
            )


class BayesianQ:
    """A normal-gamma posterior per option, updated by SMDP moment updating.

    :param mask: ``(n_states, n_actions)`` applicability of the options.
    :param prior: the prior of every option's return.
    """

    def __init__(self, mask: np.ndarray, prior: NormalGammaPrior | None = None) -> None:
        self.mask = np.asarray(mask, dtype=bool)
        p = self.prior = prior or NormalGammaPrior()
        self.mean = np.full(self.mask.shape, p.mu0)
        self.lam = np.full(self.mask.shape, p.lam)
        self.alpha = np.full(self.mask.shape, p.alpha)
        self.beta = np.full(self.mask.shape, p.beta)
        self._log_p: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        """Per state: the means it was computed from, and ``log P_Q``."""

    def mean_variance(self, state: int) -> tuple[np.ndarray, np.ndarray]:
        """``E[mu]`` and ``Var[mu]`` of every option of ``state``."""
        var = self.beta[state] / (self.lam[state] * (self.alpha[state] - 1.0))
        return self.mean[state], var

    def _return_moments(self, state: int, action: int) -> tuple[float, float]:
        """``E[R(s,a)]`` and ``E[R(s,a)**2]`` under the posterior."""
        lam, alpha = self.lam[state, action], self.alpha[state, action]
        beta = self.beta[state, action]
        mean = float(self.mean[state, action])
        second = (lam + 1.0) / lam * beta / (alpha - 1.0) + mean**2
        return mean, float(second)

    def _sample_moments(self, t: Transition, gamma: float) -> tuple[float, float]:
        """``M1`` and ``M2`` of the return ``t`` samples (module docstring)."""
        d = gamma**t.duration
        reward = d * t.reward
        m1, m2 = reward, reward**2
        if not t.terminated and t.next_mask.any():
            best = int(np.argmax(np.where(t.next_mask, self.mean[t.next_state], -np.inf)))
            e1, e2 = self._return_moments(t.next_state, best)
            m1 += d * e1
            m2 += 2.0 * reward * d * e1 + d * d * e2
        return m1, m2

    def update(self, t: Transition, gamma: float) -> None:
        """One moment update of ``(t.state, t.action)`` (module docstring)."""
        m1, m2 = self._sample_moments(t, gamma)
        s, a = t.state, t.action
        lam, mu0 = self.lam[s, a], self.mean[s, a]
        self.mean[s, a] = (lam * mu0 + m1) / (lam + 1.0)
        self.beta[s, a] += 0.5 * max(m2 - m1 * m1, 0.0) + lam * (m1 - mu0) ** 2 / (
            2.0 * (lam + 1.0)
        )
        self.lam[s, a] = lam + 1.0
        self.alpha[s, a] += 0.5
        self._log_p.pop(s, None)

    def planned_update(self, outcomes: Sequence[tuple[float, Transition]], gamma: float) -> None:
        """A planned backup of one ``(state, option)`` over its modelled ``(probability,
        transition)`` outcomes: the posterior mean re-evaluated, the counts left as they are.

        After ``n = lam - lam_prior`` real returns with moments ``M1_i`` the mean is
        ``(lam_prior mu_prior + sum_i M1_i) / lam``; re-evaluating each ``M1_i`` at the
        successors' current means, over the outcome model learned from those same ``n``
        transitions, gives ``(lam_prior mu_prior + n E[M1]) / lam``: the full backup of
        prioritised sweeping (Moore & Atkeson 1993) over the evidence already counted. It
        adds no sample, so ``lam``, ``alpha`` and ``beta`` (Dearden et al. 1998: the
        confidence the posterior earned from experience) count real transitions only.
        """
        first = outcomes[0][1]
        s, a = first.state, first.action
        expected = sum(p * self._sample_moments(t, gamma)[0] for p, t in outcomes)
        lam = self.lam[s, a]
        prior = self.prior
        self.mean[s, a] = (prior.lam * prior.mu0 + (lam - prior.lam) * expected) / lam
        self._log_p.pop(s, None)

    def log_prob_optimal(self, state: int) -> np.ndarray:
        """``log P_Q(a|s)`` over the applicable options of ``state`` (``-inf`` elsewhere)."""
        cached = self._log_p.get(state)
        if cached is not None and np.array_equal(cached[0], self.mean[state]):
            return cached[1]  # (the means are compared: a planner may write them directly)
        allowed = np.flatnonzero(self.mask[state])
        out = np.full(self.mask.shape[1], -np.inf)
        if allowed.size == 1:
            out[allowed] = 0.0
        elif allowed.size > 1:
            mean, var = self.mean_variance(state)
            m, sd = mean[allowed], np.sqrt(var[allowed])
            # x[a, k]: the k-th node of mu_a; log Phi of every other option at each node.
            x = m[:, None] + sd[:, None] * _NODES[None, :]
            log_cdf = log_ndtr((x[:, None, :] - m[None, :, None]) / sd[None, :, None])
            others = log_cdf.sum(axis=1) - np.einsum("aak->ak", log_cdf)
            log_p = _logsumexp(others + _LOG_WEIGHTS[None, :])
            out[allowed] = log_p - _logsumexp(log_p[None, :])[0]
        self._log_p[state] = (self.mean[state].copy(), out)
        return out


def _logsumexp(x: np.ndarray) -> np.ndarray:
    """``log sum exp`` over the last axis (plain numpy: scipy's is slow on small arrays)."""
    top = x.max(axis=-1)
    return top + np.log(np.exp(x - top[..., None]).sum(axis=-1))
