"""The attack base class and registry.

An attack maps a batch of policy inputs ``x [B, *obs]`` to perturbed inputs. `Attack.__call__`
is final: it runs the subclass's `run` and always projects the result onto the threat model,
so no attack can leave the ε-ball (policy-input units) or the input bounds; ε = 0 returns
the input unchanged. Attacks that keep state across steps (budgets, learned adversaries) get
`end_episode(i)` when env i's episode ends.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass
from typing import Any, ClassVar

import torch

from ..errors import AcoeError, suggest
from ..threat import ThreatModel


@dataclass
class NoParams:
    pass


class Attack:
    """Base class. Subclasses set `name`, `Params` (a dataclass of defaults) and implement `run`.

    `needs` lists victim capabilities the attack requires (``value``, ``q``).
    """

    name: ClassVar[str] = ""
    Params: ClassVar[type] = NoParams
    needs: ClassVar[tuple[str, ...]] = ()
    summary: ClassVar[str] = ""

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        if "__call__" in cls.__dict__:
            raise TypeError(f"{cls.__name__} must implement run(), not __call__ (which projects)")

    def __init__(self, threat: ThreatModel, seed: int = 0, **params: Any):
        self.threat = threat
        self.seed = seed
        self.params = build_params(self.Params, params, self.name)
        self.generator = torch.Generator().manual_seed(seed)

    def __call__(self, victim, x: torch.Tensor) -> torch.Tensor:
        x = x.detach()
        if self.threat.eps == 0.0:
            return x.clone()
        return self.threat.project(self.run(victim, x), x)

    def run(self, victim, x: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    #: whether the attack works on LSTM victims (it only reads π and V at the current step)
    supports_recurrent = False

    def check(self, victim) -> None:
        """Refuse, with the reason, a victim that lacks what this attack needs."""
        if getattr(victim, "recurrent", False) and not self.supports_recurrent:
            raise AcoeError(f"attack '{self.name}' does not support recurrent (LSTM) victims yet")
        for need in self.needs:
            if need == "q" and not victim.has_q:
                raise AcoeError(f"attack '{self.name}' needs a Q-function, which this {victim.kind} victim lacks")
            if need == "value" and not victim.has_value:
                raise AcoeError(f"attack '{self.name}' needs a value head, which this {victim.kind} victim lacks")

    def bind(self, venv) -> None:
        """Called with the evaluation envs before the first step (lookahead attacks need them)."""

    def end_episode(self, env_index: int) -> dict[str, Any]:
        """Called when env `env_index` finishes an episode; stateful attacks reset here and
        may return per-episode statistics (recorded in the episode's extras)."""
        return {}

    def describe(self) -> dict[str, Any]:
        """The attack's full parameters, as recorded in the results database."""
        return {**dataclasses.asdict(self.params), "seed": self.seed}


def build_params(cls: type, given: dict[str, Any], attack: str):
    from ..config import _coerce

    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    values = {}
    for key, value in given.items():
        if key not in names:
            known = ", ".join(names) or "none"
            raise AcoeError(f"unknown parameter '{key}' for attack '{attack}'{suggest(key, names)}; "
                            f"its parameters: {known}")
        values[key] = _coerce(key, hints[key], value, f"attack {attack}")
    params = cls(**values)
    if hasattr(params, "validate"):
        params.validate()
    return params


ATTACKS: dict[str, type[Attack]] = {}


def register(cls: type[Attack]) -> type[Attack]:
    ATTACKS[cls.name] = cls
    return cls


def parse_spec(spec: str) -> tuple[str, dict[str, str]]:
    """``"mad:steps=20,noise=0.01"`` → (``"mad"``, {``"steps"``: ``"20"``, ``"noise"``: ``"0.01"``})."""
    name, _, rest = spec.strip().partition(":")
    params: dict[str, str] = {}
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, sep, value = item.partition("=")
        if not sep:
            raise AcoeError(f"attack parameter '{item}' in '{spec}' is not key=value")
        params[key.strip()] = value.strip()
    return name, params


def make_attack(spec: str, threat: ThreatModel, seed: int = 0, **extra: Any) -> Attack:
    """An attack from its spec string (``name[:key=value,...]``) and a threat model."""
    import acoe.attacks  # noqa: F401  (registers every attack module)

    name, params = parse_spec(spec)
    if name not in ATTACKS:
        raise AcoeError(f"unknown attack '{name}'{suggest(name, ATTACKS)}; available: {', '.join(ATTACKS)}")
    return ATTACKS[name](threat, seed=seed, **params, **extra)
