"""BCL (Wu & Vorobeychik, ICML 2022): RADIAL-DQN (BCL-RADIAL) or BCL-AT's RI-FGSM adversarial
training (`at-dqn`, ``bcl_inner=at``) on a bootstrapped opportunistic curriculum over ε. The
curriculum (phases, runs per phase, selection, skips, resume) is `acoe.runs.curriculum`; the run's
final model is the last phase's best network of the inner method, so its parts are that method's."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..core.errors import AcoeError
from .at_dqn import ATDQNParams, RIFGSMWorstCase
from .radial import RadialOverlap
from .registry import method

SKIPS = ("opportunistic", "none")
#: `bcl_inner` → the registered method its phase runs are ordinary runs of
INNER_METHODS = {"radial": "radial-dqn", "at": "at-dqn"}
INNERS = tuple(INNER_METHODS)


def bcl_parts(hp) -> tuple:
    return (RadialOverlap,) if hp.bcl_inner == "radial" else (RIFGSMWorstCase,)


@method(
    "bcl-dqn",
    base="dqn",
    label="BCL",
    summary="RADIAL-DQN (or BCL-AT's RI-FGSM training) on BCL's bootstrapped curriculum over ε: phases of runs, each from the best of the last",
    parts=bcl_parts,
    preset="bcl-dqn",
    cost=8.0,
    log_prefix="radial",
    driver="acoe.runs.curriculum",
)
@dataclass
class BCLParams(ATDQNParams):
    """The inner method's settings (RADIAL-DQN's, with BCL-AT's `at_step`; the ε ramp runs inside
    every phase run) plus the curriculum's; the run's `steps` are each phase run's."""

    bcl_inner: str = field(
        default="radial",
        metadata={"help": "inner loss of the phase runs: radial (BCL-RADIAL, radial-dqn) | at (BCL-AT, at-dqn)"},
    )
    bcl_eps: float = field(default=1 / 255, metadata={"help": "ε of the last phase (policy units by default)"})

    def inner_method(self) -> str:
        """The registered method each phase run is a run of (`bcl_inner`'s)."""
        return INNER_METHODS[self.bcl_inner]

    bcl_phases: int = field(default=3, metadata={"help": "phases: ε_i = bcl_eps·i/P"})
    bcl_runs: int = field(default=3, metadata={"help": "runs per phase (the best one seeds the next phase)"})
    bcl_skip: str = field(
        default="opportunistic",
        metadata={"help": "opportunistic (jump to the largest ε the phase's best already holds) | none (every phase)"},
    )
    bcl_tolerance: float = field(
        default=0.9,
        metadata={"help": "a later ε is held when its attacked return is ≥ this × the return at the phase's ε"},
    )
    bcl_attack: str = field(default="pgd", metadata={"help": "attack that scores the runs for selection"})
    bcl_episodes: int = field(default=5, metadata={"help": "held-out episodes per selection score"})

    def env_steps(self, steps: int) -> int:
        """The most env steps a BCL run of `steps` per phase run trains (every phase, every run;
        opportunistic skips train fewer)."""
        return steps * self.bcl_phases * self.bcl_runs

    def validate(self, n_envs: int) -> None:
        super().validate(n_envs)
        from ..attacks import parse_spec
        from ..attacks.base import ATTACKS
        from ..policy.threat import check_eps

        check_eps(self.bcl_eps)
        for key in ("bcl_phases", "bcl_runs", "bcl_episodes"):
            if getattr(self, key) < 1:
                raise AcoeError(f"{key} must be at least 1, got {getattr(self, key)}")
        if self.bcl_inner not in INNERS:
            raise AcoeError(f"unknown bcl_inner '{self.bcl_inner}' (use {', '.join(INNERS)})")
        if self.bcl_skip not in SKIPS:
            raise AcoeError(f"unknown bcl_skip '{self.bcl_skip}' (use {', '.join(SKIPS)})")
        if not 0 < self.bcl_tolerance <= 1:
            raise AcoeError(f"bcl_tolerance must be in (0, 1], got {self.bcl_tolerance}")
        name, _ = parse_spec(self.bcl_attack)
        if name != "none" and name not in ATTACKS:
            raise AcoeError(f"bcl_attack: unknown attack '{name}'")
