"""``ugrl guarantee --smdp FILE [--json]``: certify the guarantee on a small SMDP in JSON.

The file (goal-only reward 1 on arrival; states are the names used)::

    {"gamma": 0.99, "lam": 0.3, "kappa": 0.6, "horizon": "auto" | 3, "goal": "goal",
     "options": [{"state": "s0", "name": "retry",
                  "outcomes": [{"next": "s0", "p": 0.9, "duration": 0.1},
                               {"next": "goal", "p": 0.1, "duration": 0.1}]}, ...]}

It computes the exact ``Q_T`` and ``H_w``, then the composite-optimal policy at the corners
of the ``[l, u]`` box that keeps the least task value (:func:`algos.certify.certify`), and
prints the bound and the worst kept fraction. A fixed horizon below ``H_w`` is certified as
given (so the violation it allows is shown) and reported; the guarantee then does not hold.
Exit status: 0 the guarantee holds, 1 it does not, 2 bad input.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from algos.bounds import UserRewardBounds
from algos.certify import Certificate, certify
from envs.smdp import OptionModel, model_from_options
from ugrl.config import ConfigError


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class OutcomeSpec(_Strict):
    next: str
    p: float = Field(gt=0, le=1)
    duration: float = Field(gt=0)


class OptionEntry(_Strict):
    state: str
    name: str
    outcomes: list[OutcomeSpec] = Field(min_length=1)


class SmdpFile(_Strict):
    """The JSON schema of ``--smdp``."""

    gamma: float = Field(gt=0, lt=1)
    lam: float = Field(ge=0, lt=1)
    kappa: float = Field(gt=0, le=1)
    horizon: float | Literal["auto"] = "auto"
    goal: str
    options: list[OptionEntry] = Field(min_length=1)

    def model(self) -> OptionModel:
        """The option model; states in order of first mention, the goal last if unmentioned."""
        names = [o.state for o in self.options] + [
            out.next for o in self.options for out in o.outcomes
        ]
        states = list(dict.fromkeys([*names, self.goal]))
        return model_from_options(
            states,
            self.goal,
            [
                (o.state, o.name, [(out.next, out.p, out.duration) for out in o.outcomes])
                for o in self.options
            ],
            start=self.options[0].state,
        )


def read_smdp(path: str | Path) -> SmdpFile:
    """Read and validate an ``--smdp`` file; errors name the file and the offending key."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as err:
        raise ConfigError(f"cannot read SMDP file {path}: {err.strerror}") from None
    except json.JSONDecodeError as err:
        raise ConfigError(f"{path}: not valid JSON: {err}") from None
    try:
        return SmdpFile.model_validate(data)
    except ValidationError as err:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or '(top)'}: {e['msg']}" for e in err.errors()
        )
        raise ConfigError(f"{path}: invalid SMDP: {problems}") from None


def certify_file(spec: SmdpFile) -> Certificate:
    """Certify the file's SMDP at its horizon (``auto``: ``H_w``)."""
    from algos.value_iteration import weighted_horizon

    model = spec.model()
    if spec.lam >= spec.kappa:
        raise ValueError(f"need lam < kappa, got lam={spec.lam}, kappa={spec.kappa}")
    horizon = weighted_horizon(model, spec.gamma) if spec.horizon == "auto" else spec.horizon
    return certify(model, spec.gamma, UserRewardBounds(spec.lam, spec.kappa, horizon))


def _uncovered_lines(model: OptionModel, uncovered: tuple[int, ...]) -> list[str]:
    """One line per state the guarantee says nothing of, with why (no option, or no route)."""
    return [
        f"{model.state_names[s]}: "
        + ("no applicable option" if s in model.stranded else "no route of options to the goal")
        for s in uncovered
    ]


def smdp_guarantee_command(args: argparse.Namespace) -> int:
    """The ``--smdp`` branch of ``ugrl guarantee``: print, and exit 0 / 1 as it holds."""
    spec = read_smdp(args.smdp)
    cert = certify_file(spec)
    model = spec.model()
    if args.json:
        print(
            json.dumps(
                {
                    "bound": cert.bound,
                    "worst_kept": cert.worst_kept,
                    "horizon": cert.horizon,
                    "h_w": cert.h_w,
                    "horizon_ok": cert.horizon_ok,
                    "corners": cert.corners,
                    "exhaustive": cert.exhaustive,
                    "holds": cert.holds,
                    "no_option": [model.state_names[s] for s in model.stranded],
                    "uncovered": [model.state_names[s] for s in cert.uncovered],
                }
            )
        )
        return 0 if cert.holds else 1
    print(
        f"SMDP {args.smdp}: {model.n_states} states, {int(model.mask.sum())} options, "
        f"{'deterministic' if model.deterministic else 'stochastic'} outcomes, gamma={spec.gamma}"
    )
    print(f"bounds: lam={spec.lam}, kappa={spec.kappa}, H={cert.horizon:.6g} (H_w={cert.h_w:.6g})")
    if not cert.horizon_ok:
        print(
            f"WARNING: horizon {cert.horizon:.6g} is below H_w = {cert.h_w:.6g}: the theorem "
            "does not apply (theory.md 4a); certified as given"
        )
    search = "every corner" if cert.exhaustive else "a local search over corners"
    print(f"guaranteed fraction of the task value:  {cert.bound:.4f}")
    if cert.uncovered:
        print(f"not claimed from {len(cert.uncovered)} state(s) of optimal task value 0:")
        for line in _uncovered_lines(model, cert.uncovered):
            print(f"  {line}")
    print(
        f"worst kept fraction found ({search} of the [l, u] box, {cert.corners} corners): "
        f"{cert.worst_kept:.4f} from {model.state_names[cert.worst_start]}"
    )
    print(f"the guarantee {'holds' if cert.holds else 'does NOT hold'}")
    return 0 if cert.holds else 1
