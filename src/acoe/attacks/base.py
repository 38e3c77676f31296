"""The attack base class and registry.

An attack maps a batch of policy inputs ``x [B, *obs]`` to perturbed inputs. `Attack.__call__`
is final: it runs the subclass's `run` and always projects the result onto the threat model,
so no attack can leave the ε-ball (policy-input units) or the input bounds; ε = 0 returns
the input unchanged. Attacks that keep state across steps (budgets, learned adversaries) get
`end_episode(i)` when env i's episode ends.

What the rest of acoe needs to know about an attack lives on its class (ClassVars): its display
`label`, its `kind` (one of `ATTACK_KINDS`), the env ε preset it defaults to (`eps_group`), its
place in the standard suite (`standard`), the victims it is defined for (`victim_kinds`), the
capabilities it needs (`needs`), whether it handles LSTM victims (`supports_recurrent`) and
whether it acts on the current input alone (`myopic`) and the balls it handles (`norms`: an
attack spec's ``norm=l2`` puts it in that ball, see `make_attack`). `register` files a class under its name
in `ATTACKS` (what `make_attack` builds) and `CATALOG` (every name an evaluation can show: the
attacks, ``none`` for the unperturbed policy and ``worst``, the per-episode ensemble that the
evaluation suite computes); `attack_label`, `eps_group` and `standard_suite` read them.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass
from typing import Any, ClassVar, cast

import torch

from ..core.coercion import coerce
from ..core.errors import AcoeError, suggest
from ..policy.threat import ThreatModel, check_norm

#: Attack families (`Attack.kind`).
ATTACK_KINDS = ("none", "random", "gradient", "learned", "timed", "critical-state", "ensemble")
#: Entries of an env's ε preset (`envs.eps_presets`) an attack can default to (`Attack.eps_group`).
EPS_GROUPS = ("pgd", "mad")


@dataclass
class NoParams:
    pass


class Attack:
    """Base class. Subclasses set `name`, `kind`, `Params` (a dataclass of defaults) and
    implement `run`; the other ClassVars below describe the attack to the rest of acoe.

    `needs` lists victim capabilities the attack requires (``value``, ``q``).
    """

    name: ClassVar[str] = ""
    #: implementation version: bumped when the same spec would give different numbers, so a
    #: grid's evaluation cells of an older version are not taken as done (see `spec_version`)
    version: ClassVar[int] = 1
    Params: ClassVar[type] = NoParams
    needs: ClassVar[tuple[str, ...]] = ()
    summary: ClassVar[str] = ""
    #: the name in tables and plots ("": the attack's `name`)
    label: ClassVar[str] = ""
    #: the attack's family, one of `ATTACK_KINDS`
    kind: ClassVar[str] = ""
    #: the entry of the env's ε preset it uses where no ε is given (one of `EPS_GROUPS`)
    eps_group: ClassVar[str] = "pgd"
    #: position in the standard suite (``all``, and ``worst``'s default members); None: not in it
    standard: ClassVar[int | None] = None
    #: the victim kinds (gaussian, categorical, q) the attack is defined for; None: any
    victim_kinds: ClassVar[tuple[str, ...] | None] = None
    #: whether the attack works on LSTM victims (it only reads π and V at the current step)
    supports_recurrent: ClassVar[bool] = False
    #: whether it acts on the current input alone (it can then be a timed or critical-point
    #: attack's inner attack); false for attacks that choose when, or per episode
    myopic: ClassVar[bool] = True
    #: the threat-model norms (`policy.threat.NORMS`) the attack handles
    norms: ClassVar[tuple[str, ...]] = ("linf",)

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        if "__call__" in cls.__dict__:
            raise TypeError(f"{cls.__name__} must implement run(), not __call__ (which projects)")

    def __init__(self, threat: ThreatModel, seed: int = 0, **params: Any):
        if threat.norm not in self.norms:
            raise AcoeError(f"attack '{self.name}' handles the {' and '.join(self.norms)} ball, not {threat.norm}")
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

    def check(self, victim) -> None:
        """Refuse, with the reason, a victim that lacks what this attack needs."""
        space = getattr(getattr(victim, "model", None), "observation_space", None)
        if space is not None and type(space).__name__ != "Box":
            raise AcoeError(
                f"attack '{self.name}' perturbs vector or image (Box) observations; this policy observes {space}"
            )
        if getattr(victim, "recurrent", False) and not self.supports_recurrent:
            raise AcoeError(f"attack '{self.name}' does not support recurrent (LSTM) victims yet")
        for need in self.needs:
            if need == "q" and not victim.has_q:
                raise AcoeError(f"attack '{self.name}' needs a Q-function, which this {victim.kind} victim lacks")
            if need == "value" and not victim.has_value:
                raise AcoeError(f"attack '{self.name}' needs a value head, which this {victim.kind} victim lacks")
        if self.victim_kinds is not None and victim.kind not in self.victim_kinds:
            raise AcoeError(
                f"attack '{self.name}' is defined for {' or '.join(self.victim_kinds)} victims, "
                f"not this {victim.kind} one"
            )

    def bind(self, venv) -> None:
        """Called with the evaluation envs before the first step (lookahead attacks need them)."""

    def end_episode(self, env_index: int) -> dict[str, Any]:
        """Called when env `env_index` finishes an episode; stateful attacks reset here and
        may return per-episode statistics (recorded in the episode's extras)."""
        return {}

    def describe(self) -> dict[str, Any]:
        """The attack's full parameters, as recorded in the results database (the norm only where
        it is not L∞, a partial threat's ``dims``/``eps_dim`` only where given, so full L∞
        evaluations keep the parameters they always had)."""
        norm = {} if self.threat.norm == "linf" else {"norm": self.threat.norm}
        partial = self.threat.describe()  # dims, eps_dim of a partial threat; {} for the full one
        return {**dataclasses.asdict(self.params), "seed": self.seed, "version": self.version, **norm, **partial}


def build_params(cls: type, given: dict[str, Any], attack: str):
    """The `Params` dataclass `cls` from spec strings `given` (coerced to the field types, then
    the dataclass's own ``validate``); an unknown key names the attack's parameters."""
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    values = {}
    for key, value in given.items():
        if key not in names:
            known = ", ".join(names) or "none"
            raise AcoeError(
                f"unknown parameter '{key}' for attack '{attack}'{suggest(key, names)}; its parameters: {known}"
            )
        values[key] = coerce(key, hints[key], value, f"attack {attack}")
    params = cls(**values)
    if hasattr(params, "validate"):
        params.validate()
    return params


#: The attacks `make_attack` builds, by name, in registration order.
ATTACKS: dict[str, type[Attack]] = {}
#: Every name an evaluation can show: the attacks, ``none`` and ``worst`` (see the module docstring).
CATALOG: dict[str, type[Attack]] = {}


def register(cls: type[Attack], buildable: bool = True) -> type[Attack]:
    """File `cls` under its name (class decorator); `buildable` false keeps it out of `ATTACKS`
    (``none`` and ``worst``: names an evaluation knows, but no attack to build)."""
    if not cls.name:
        raise TypeError(f"{cls.__name__} needs a name to be registered")
    if cls.kind not in ATTACK_KINDS:
        raise TypeError(f"attack '{cls.name}': kind {cls.kind!r} is not one of {', '.join(ATTACK_KINDS)}")
    if cls.eps_group not in EPS_GROUPS:
        raise TypeError(f"attack '{cls.name}': eps_group {cls.eps_group!r} is not one of {', '.join(EPS_GROUPS)}")
    CATALOG[cls.name] = cls
    if buildable:
        ATTACKS[cls.name] = cls
    return cls


def attack_label(name: str) -> str:
    """The display name of attack `name` (``pgd`` → ``PGD``, ``none`` → ``Unperturbed``); an
    unknown name is its own label."""
    cls = CATALOG.get(name)
    return (cls.label or cls.name) if cls is not None else name


def eps_group(name: str) -> str:
    """The ε preset entry (``pgd`` | ``mad``) attack `name` defaults to; ``pgd`` for unknown names."""
    cls = CATALOG.get(name)
    return cls.eps_group if cls is not None else "pgd"


def standard_suite() -> tuple[str, ...]:
    """The standard suite's attacks (``all`` without ``none`` and ``worst``; ``worst``'s default
    members), in their `Attack.standard` order."""
    return tuple(
        c.name
        for c in sorted((c for c in ATTACKS.values() if c.standard is not None), key=lambda c: cast(int, c.standard))
    )


def is_myopic(spec: str) -> bool:
    """Whether the attack of `spec` acts on the current input alone (`Attack.myopic`); an unknown
    name counts as myopic here (building it reports it)."""
    cls = CATALOG.get(parse_spec(spec)[0])
    return cls is None or cls.myopic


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


def linf_default(spec: str) -> str:
    """`spec` without an explicit ``norm=linf`` (the default), so that it names the same
    evaluation, and grid cell, as the spec that leaves the norm out."""
    name, params = parse_spec(spec)
    if params.get("norm") != "linf":
        return spec.strip()
    del params["norm"]
    return name + (":" + ",".join(f"{k}={v}" for k, v in params.items()) if params else "")


def spec_version(spec: str) -> str | None:
    """The implementation version(s) an attack spec evaluates with, for grid cell keys: None
    where every attack involved is at version 1 (so cells from before versioning keep their
    keys), else e.g. ``"2"`` or, for ``worst``, ``"mad=2,pgd=2"`` over its members."""
    name, params = parse_spec(spec)
    if name == "worst":
        members = [m for m in params.get("members", "+".join(standard_suite())).split("+") if m]
        versions = {parse_spec(m)[0]: ATTACKS[parse_spec(m)[0]].version for m in members if parse_spec(m)[0] in ATTACKS}
        changed = {k: v for k, v in sorted(versions.items()) if v != 1}
        return ",".join(f"{k}={v}" for k, v in changed.items()) or None
    cls = ATTACKS.get(name)
    return str(cls.version) if cls is not None and cls.version != 1 else None


def make_attack(spec: str, threat: ThreatModel, seed: int = 0, **extra: Any) -> Attack:
    """An attack from its spec string (``name[:key=value,...]``) and a threat model; a spec's
    ``norm`` (``linf`` | ``l2`` | ``l1``) puts the threat model in that ball, its ``dims``
    (``+``-separated indices, ranges, feature names) and ``eps_dim`` (``+``-separated per-dimension
    ε multipliers) make it partial (`ThreatModel.restrict`), as do keywords ``dims``/``eps_dim``
    in `extra` (text or sequences; the spec's win)."""
    name, params = parse_spec(spec)
    if name not in ATTACKS:
        raise AcoeError(f"unknown attack '{name}'{suggest(name, ATTACKS)}; available: {', '.join(ATTACKS)}")
    if "norm" in params:
        threat = threat.with_norm(check_norm(params.pop("norm")))
    partial = {k: src.pop(k) for src in (extra, params) for k in ("dims", "eps_dim") if k in src}  # spec wins
    if partial:
        threat = threat.restrict(partial.get("dims"), partial.get("eps_dim"))
    return ATTACKS[name](threat, seed=seed, **params, **extra)


class Clean(Attack):
    """``none``: the unperturbed policy (evaluated without an attack, at ε 0)."""

    name = "none"
    label = "Unperturbed"
    kind = "none"
    supports_recurrent = True
    summary = "no attack: the unperturbed policy"

    def run(self, victim, x):
        return x


class Worst(Attack):
    """``worst``: per episode, the worst of its member attacks (an AutoAttack-style ensemble); the
    evaluation suite computes it from the members' episodes (`evaluation.worst_of`)."""

    name = "worst"
    label = "Worst"
    kind = "ensemble"
    eps_group = "mad"
    myopic = False
    summary = "per-episode worst of its members (default: the standard suite)"


register(Clean, buildable=False)
register(Worst, buildable=False)
