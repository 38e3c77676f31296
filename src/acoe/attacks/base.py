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
    #: implementation version: bumped when the same spec would give different numbers, so a
    #: grid's evaluation cells of an older version are not taken as done (see `spec_version`)
    version: ClassVar[int] = 1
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
        return {**dataclasses.asdict(self.params), "seed": self.seed, "version": self.version}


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


def spec_version(spec: str) -> str | None:
    """The implementation version(s) an attack spec evaluates with, for grid cell keys: None
    where every attack involved is at version 1 (so cells from before versioning keep their
    keys), else e.g. ``"2"`` or, for ``worst``, ``"mad=2,pgd=2"`` over its members."""
    import acoe.attacks  # noqa: F401  (registers every attack module)

    name, params = parse_spec(spec)
    if name == "worst":
        from .suite import STANDARD

        members = [m for m in params.get("members", "+".join(STANDARD)).split("+") if m]
        versions = {parse_spec(m)[0]: ATTACKS[parse_spec(m)[0]].version for m in members
                    if parse_spec(m)[0] in ATTACKS}
        changed = {k: v for k, v in sorted(versions.items()) if v != 1}
        return ",".join(f"{k}={v}" for k, v in changed.items()) or None
    cls = ATTACKS.get(name)
    return str(cls.version) if cls is not None and cls.version != 1 else None


def make_attack(spec: str, threat: ThreatModel, seed: int = 0, **extra: Any) -> Attack:
    """An attack from its spec string (``name[:key=value,...]``) and a threat model."""
    import acoe.attacks  # noqa: F401  (registers every attack module)

    name, params = parse_spec(spec)
    if name not in ATTACKS:
        raise AcoeError(f"unknown attack '{name}'{suggest(name, ATTACKS)}; available: {', '.join(ATTACKS)}")
    return ATTACKS[name](threat, seed=seed, **params, **extra)
