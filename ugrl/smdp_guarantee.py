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
from typing import Annotated, Literal

from pydantic import AllowInfNan, BaseModel, ConfigDict, Field, Strict, ValidationError

from algos.bounds import UserRewardBounds
from algos.certify import Certificate, certify
from envs.command_log import strict_json
from envs.smdp import OptionModel, model_from_options
from envs.smdp_values import weighted_horizon
from ugrl.config import ConfigError
from ugrl.files import read_regular_text


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


Number = Annotated[float, Strict(), AllowInfNan(False)]
"""A JSON number only (not ``"0.9"``, not ``true``), finite (``1e400`` reads as infinity)."""


Name = Annotated[str, Field(min_length=1, max_length=200)]


class OutcomeSpec(_Strict):
    next: Name
    p: Number = Field(gt=0, le=1)
    duration: Number = Field(gt=0)


class OptionEntry(_Strict):
    state: Name
    name: Name
    outcomes: list[OutcomeSpec] = Field(min_length=1)


class SmdpFile(_Strict):
    """The JSON schema of ``--smdp``."""

    gamma: Number = Field(gt=0, lt=1)
    lam: Number = Field(ge=0, lt=1)
    kappa: Number = Field(gt=0, le=1)
    horizon: Annotated[Number, Field(ge=1)] | Literal["auto"] = "auto"
    goal: Name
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


MAX_FILE_BYTES = 64 * 2**20
"""Largest ``--smdp`` file read (about 500,000 options): a larger one is refused unread."""

MAX_STATES = 200_000
MAX_TABLE = 20_000_000
"""Limits on the option model: states, and entries of its dense ``states x option names x
outcomes`` table (options with the same name share a column). Within them a certificate
takes memory and time that grow with the number of outcomes (sparse solves); beyond them
the file is refused, naming the limit."""


def read_smdp(path: str | Path) -> SmdpFile:
    """Read and validate an ``--smdp`` file; errors name the file and the offending key.

    Only a regular file of at most :data:`MAX_FILE_BYTES` is read (``/dev/zero`` or a pipe
    would never end); numbers must be finite JSON numbers (:func:`strict_json`).
    """
    text = read_regular_text(Path(path), MAX_FILE_BYTES, "SMDP file")
    try:
        data = strict_json(text)
    except json.JSONDecodeError as err:
        raise ConfigError(f"{path}: not valid JSON: {err}") from None
    except ValueError as err:
        raise ConfigError(f"{path}: not valid JSON: {err}") from None
    except RecursionError:
        raise ConfigError(f"{path}: not valid JSON: nested too deeply") from None
    try:
        spec = SmdpFile.model_validate(data)
    except ValidationError as err:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or '(top)'}: {e['msg']}" for e in err.errors()[:5]
        )
        more = f" (and {err.error_count() - 5} more)" if err.error_count() > 5 else ""
        raise ConfigError(f"{path}: invalid SMDP: {problems}{more}") from None
    _check_size(path, spec)
    return spec


def _check_size(path: str | Path, spec: SmdpFile) -> None:
    states = {o.state for o in spec.options} | {
        out.next for o in spec.options for out in o.outcomes
    }
    names = {o.name for o in spec.options}
    k = max(len(o.outcomes) for o in spec.options)
    table = (len(states) + 1) * len(names) * k
    if len(states) > MAX_STATES:
        raise ConfigError(f"{path}: {len(states)} states, more than the limit of {MAX_STATES}")
    if table > MAX_TABLE:
        raise ConfigError(
            f"{path}: {len(states)} states x {len(names)} option names x {k} outcomes = "
            f"{table} table entries, more than the limit of {MAX_TABLE}; options that do the "
            "same thing in different states can share a name"
        )


def certify_file(spec: SmdpFile, model: OptionModel) -> Certificate:
    """Certify the file's SMDP (``model = spec.model()``) at its horizon (``auto``: ``H_w``)."""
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
    model = spec.model()
    cert = certify_file(spec, model)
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
                    "search": cert.search,
                    "holds": cert.holds,
                    "no_option": [model.state_names[s] for s in model.stranded],
                    "uncovered": [model.state_names[s] for s in cert.uncovered],
                },
                allow_nan=False,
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
    search = {
        "exhaustive": "every corner",
        "local": "a local search over corners",
        "structured": "the structured corners only (too many options for a search)",
    }[cert.search]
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
