"""The layering of the package, and the single places that know attack metadata and policy inputs.

The packages are layers (`LAYERS`, lowest first): a module may import its own layer and those
below it, never one above, at module level or inside a function; the only upward import is the
package face (`acoe/__init__.py`). Every module of the package is scanned (relative imports
resolved), and the algorithms the registry loads dynamically are imported in a fresh interpreter
to see what they pull in. Old module paths (pickled in committed checkpoints) still import.
"""

import ast
import importlib
import json
import pkgutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

import acoe

#: The layers, lowest first; each imports only from itself and the ones before it.
LAYERS = (
    "acoe.core",
    "acoe.policy",
    "acoe.envs",
    "acoe.bounds",
    "acoe.attacks",
    "acoe.algorithms",
    "acoe.runs",
    "acoe.evaluation",
    "acoe.experiments",
    "acoe.reporting",
    "acoe.cli",
)
SRC = Path(acoe.__file__).parent


def _layer(module: str) -> int | None:
    return next((i for i, p in enumerate(LAYERS) if module == p or module.startswith(p + ".")), None)


def _modules() -> list[tuple[str, Path]]:
    out = []
    for f in sorted(SRC.rglob("*.py")):
        parts = list(f.relative_to(SRC.parent).with_suffix("").parts)
        out.append((".".join(parts[:-1] if parts[-1] == "__init__" else parts), f))
    return out


def _imports_in(source: str, module: str, package: bool = False) -> set[str]:
    """Every acoe module the `source` of module `module` imports, at module level or inside
    functions (relative imports resolved; ``from a import b`` counts a and a.b)."""
    base_parts = module.split(".") if package else module.rsplit(".", 1)[0].split(".")
    out = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            base = base_parts[: len(base_parts) - node.level + 1] if node.level else []
            name = ".".join(base + ([node.module] if node.module else []))
            out |= {name} | {f"{name}.{a.name}" for a in node.names}
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
    return {n for n in out if n == "acoe" or n.startswith("acoe.")}


def _upward(module: str, path: Path) -> list[str]:
    mine = _layer(module)
    if mine is None:  # the package face
        return []
    found = _imports_in(path.read_text(), module, package=path.name == "__init__.py")
    return sorted(n for n in found if (_layer(n) or 0) > mine)


def test_every_module_sits_in_a_layer():
    assert [m for m, _ in _modules() if _layer(m) is None] == ["acoe"]


@pytest.mark.parametrize("module, path", _modules(), ids=lambda v: v if isinstance(v, str) else "")
def test_no_module_imports_a_layer_above_its_own(module, path):
    assert _upward(module, path) == []


def test_the_source_scan_sees_function_level_and_relative_imports():
    src = "import torch\nfrom ..core.errors import AcoeError\n\n\ndef f():\n    from ..attacks.gradient import signed_ascent\n"
    assert _imports_in(src, "acoe.policy.probe") == {
        "acoe.core.errors",
        "acoe.core.errors.AcoeError",
        "acoe.attacks.gradient",
        "acoe.attacks.gradient.signed_ascent",
    }
    nested = "def g():\n    import acoe.algorithms.cacoe.blocks\n    from ..runs.config import _coerce\n"
    assert _imports_in(nested, "acoe.attacks.probe") == {
        "acoe.algorithms.cacoe.blocks",
        "acoe.runs.config",
        "acoe.runs.config._coerce",
    }
    assert _imports_in("from . import beliefs as B\n", "acoe.algorithms.cacoe", package=True) == {
        "acoe.algorithms.cacoe",
        "acoe.algorithms.cacoe.beliefs",
    }


def _imported(module: str) -> set[str]:
    """The acoe modules a fresh interpreter holds after ``import module``."""
    code = (
        f"import json, sys, {module}; "
        "print(json.dumps(sorted(m for m in sys.modules if m == 'acoe' or m.startswith('acoe.'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


def test_what_the_registry_loads_dynamically_stays_below_the_runs():
    # every registered method (imported by name) pulls in no layer above the algorithms
    code = (
        "import json, sys; from acoe.algorithms import methods; methods(); "
        "print(json.dumps(sorted(m for m in sys.modules if m.startswith('acoe.'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    names = json.loads(out.stdout.strip().splitlines()[-1])
    assert "acoe.algorithms.cacoe.delta_ppo" in names and "acoe.algorithms.protected" in names
    assert [n for n in names if (_layer(n) or 0) > LAYERS.index("acoe.algorithms")] == []


def test_the_attacks_do_not_import_the_evaluation_suite():
    names = _imported("acoe.attacks")
    assert {"acoe.attacks.critical", "acoe.attacks.gradient", "acoe.attacks.learned", "acoe.attacks.timed"} <= names
    assert [n for n in names if (_layer(n) or 0) > LAYERS.index("acoe.attacks")] == []


def test_old_module_paths_import_the_moved_modules():
    """Checkpoints pickle classes by module path: each old path answers with the module now at
    the new one (the same object), and the moved objects keep their identities."""
    from acoe.core.aliases import MOVED

    for old, new in MOVED.items():
        if old in ("acoe.envs", "acoe.evaluation"):  # packages now, under their old names
            continue
        assert importlib.import_module(old) is importlib.import_module(new), old
    import acoe.algorithms.delta_ppo
    from acoe.algorithms.cacoe.delta_ppo import DeltaPPOParams

    assert acoe.algorithms.delta_ppo.DeltaPPOParams is DeltaPPOParams
    import acoe.attacks.gradient
    import acoe.core.coercion
    import acoe.policy.ascent
    import acoe.policy.distributions
    import acoe.policy.victim
    import acoe.runs.config

    assert acoe.attacks.gradient.signed_ascent is acoe.policy.ascent.signed_ascent
    assert acoe.attacks.gradient.start_point is acoe.policy.ascent.start_point
    assert acoe.policy.victim.kl is acoe.policy.distributions.kl
    assert acoe.runs.config._coerce is acoe.core.coercion.coerce


def test_the_package_tree_lists_every_layer():
    packages = {info.name for info in pkgutil.iter_modules(acoe.__path__)}
    assert packages == {p.split(".")[1] for p in LAYERS}  # (presets/ holds YAML, no module)


# -- victim adapters: the LSTM one registers from acoe.policy.recurrent --------------------------------
def test_lstm_policies_get_the_recurrent_victim_once_agents_can_load():
    import acoe.runs.agent
    from acoe.policy.recurrent import RecurrentVictim
    from acoe.policy.victim import ActorQVictim, Victim, adapter_for

    assert acoe.runs.agent.RecurrentVictim is RecurrentVictim  # loading agents imports the adapter's module
    assert issubclass(RecurrentVictim, Victim) and RecurrentVictim.recurrent and not Victim.recurrent
    assert adapter_for(SimpleNamespace(lstm_actor=object())) is RecurrentVictim
    assert adapter_for(SimpleNamespace(q_net=object())) is Victim
    assert adapter_for(SimpleNamespace(), default=ActorQVictim) is ActorQVictim


# -- attack metadata: on the classes, read through the registry ----------------------------------
def test_attack_metadata_gives_the_suite_and_the_tables_their_values():
    from acoe.attacks.base import ATTACKS, CATALOG, attack_label, eps_group, standard_suite
    from acoe.evaluation.suite import STANDARD, default_eps, expand, known_attacks

    assert standard_suite() == STANDARD == ("random", "fgsm", "pgd", "pgd-action", "mad")
    assert expand(["all"]) == ["none", "random", "fgsm", "pgd", "pgd-action", "mad", "worst"]
    # the paper's ε: MAD 0.15 for mad, random and worst; PGD 0.1 for the rest
    assert {n for n in CATALOG if eps_group(n) == "mad"} == {"mad", "random", "worst"}
    assert default_eps("worst", "CartPole-v1") == 0.15 and default_eps("pgd-action", "CartPole-v1") == 0.1
    assert default_eps("no-such-attack", "CartPole-v1") == 0.1
    labels = {
        "none": "Unperturbed",
        "random": "Random",
        "fgsm": "FGSM",
        "pgd": "PGD",
        "pgd-action": "PGD-action",
        "mad": "MAD",
        "worst": "Worst",
        "rs": "RS",
        "optimal": "Optimal",
        "paad": "PA-AD",
        "timed": "Timed",
        "critical": "Critical",
        "mad-sappo": "mad-sappo",
        "no-such-attack": "no-such-attack",
    }
    assert {n: attack_label(n) for n in labels} == labels
    # none and worst are names an evaluation knows, not attacks make_attack builds
    assert "none" not in ATTACKS and "worst" not in ATTACKS and set(ATTACKS) <= set(CATALOG)
    assert known_attacks() == ["none", *ATTACKS, "worst", "all"]


def test_attack_kinds_and_victim_kinds():
    from acoe.attacks.base import CATALOG
    from acoe.attacks.learned import KINDS

    kinds = {n: c.kind for n, c in CATALOG.items()}
    assert KINDS == ("optimal", "paad", "rs") and {n for n, k in kinds.items() if k == "learned"} == set(KINDS)
    assert kinds["none"] == "none" and kinds["random"] == "random" and kinds["worst"] == "ensemble"
    assert kinds["timed"] == "timed" and kinds["critical"] == "critical-state"
    assert {n for n, k in kinds.items() if k == "gradient"} == {
        "fgsm",
        "pgd",
        "pgd-action",
        "mad",
        "mad-sappo",
        "critic-sappo",
        "pgd-sadqn",
    }
    assert {n for n, c in CATALOG.items() if not c.myopic} == {"timed", "critical", "worst"}
    assert CATALOG["mad-sappo"].victim_kinds == ("gaussian", "categorical")
    assert CATALOG["pgd-sadqn"].victim_kinds == ("q", "categorical") and CATALOG["pgd"].victim_kinds is None


def test_registering_an_attack_without_a_known_kind_is_refused():
    from acoe.attacks.base import ATTACKS, Attack, register

    class Nameless(Attack):
        kind = "gradient"

    class Odd(Attack):
        name = "odd-test-attack"
        kind = "telepathic"

    class Greedy(Attack):
        name = "greedy-test-attack"
        kind = "gradient"
        eps_group = "train"

    for cls, message in ((Nameless, "needs a name"), (Odd, "kind 'telepathic'"), (Greedy, "eps_group 'train'")):
        with pytest.raises(TypeError, match=message):
            register(cls)
    assert "odd-test-attack" not in ATTACKS and "greedy-test-attack" not in ATTACKS


@pytest.mark.parametrize("attack", ["timed", "critical"])
def test_inner_attacks_must_be_myopic(attack):
    from acoe.attacks import make_attack
    from acoe.core.errors import AcoeError
    from acoe.policy.threat import ThreatModel

    for inner in ("timed", "critical", "worst", "timed:budget=3"):
        with pytest.raises(AcoeError, match="inner attack must be myopic"):
            make_attack(f"{attack}:inner={inner}", ThreatModel(0.1))
    assert make_attack(f"{attack}:inner=mad", ThreatModel(0.1)).inner.name == "mad"


# -- policy inputs: one place builds the threat model ------------------------------------------
class _Normalizer(SimpleNamespace):
    pass


def _model(shape, normalizer=None):
    return SimpleNamespace(observation_space=SimpleNamespace(shape=shape), get_vec_normalize_env=lambda: normalizer)


def test_policy_input_of_a_model_in_training():
    from acoe.policy.inputs import PolicyInput

    var = np.array([4.0, 0.25], dtype=np.float64)
    norm = _Normalizer(norm_obs=True, clip_obs=5.0, obs_rms=SimpleNamespace(var=var), epsilon=0.0)
    inp = PolicyInput.from_model(_model((2,), norm))
    assert (inp.shape, inp.pixels, inp.low, inp.high) == ((2,), False, -5.0, 5.0)
    np.testing.assert_allclose(inp.raw_scale, [0.5, 2.0])  # 1 / σ
    x = torch.zeros(3, 2)
    t = inp.threat(0.1, "raw")
    torch.testing.assert_close(t.radius_like(x), torch.tensor([[0.05, 0.2]]))
    assert inp.threat(0.1).radius(x) == pytest.approx(0.1) and inp.threat(0.1).box(x + 4.98)[1].max() == 5.0
    # without observation normalization: unbounded, raw = policy units
    plain = PolicyInput.from_model(_model((2,), _Normalizer(norm_obs=False)))
    assert (plain.low, plain.high, plain.raw_scale) == (None, None, None)
    assert PolicyInput.from_model(_model((4,))).raw_scale is None
    # pixels (3-D inputs): [0, 1], 0–255 intensity units
    pix = PolicyInput.from_model(_model((4, 84, 84)))
    assert (pix.pixels, pix.low, pix.high, pix.raw_scale) == (True, 0.0, 1.0, pytest.approx(1 / 255))


def test_policy_input_flat_is_the_lstm_view():
    from acoe.policy.inputs import PolicyInput

    low = -np.arange(6, dtype=np.float32).reshape(2, 3)
    inp = PolicyInput((2, 3), low=low, high=np.float32(1.0), raw_scale=np.array([1.0, 2.0, 3.0], np.float32))
    flat = inp.flat()
    assert flat.shape == (6,) and flat.high == 1.0
    np.testing.assert_array_equal(flat.low, [0, -1, -2, -3, -4, -5])
    np.testing.assert_array_equal(flat.raw_scale, [1, 2, 3, 1, 2, 3])  # broadcast over the shape, then flattened
    x = torch.zeros(5, 2, 3)
    lo, hi = inp.threat(0.5, "raw").box(x)
    flo, fhi = flat.threat(0.5, "raw").box(x.flatten(1))
    torch.testing.assert_close(flo, lo.flatten(1))
    torch.testing.assert_close(fhi, hi.flatten(1))


def test_victims_and_agents_build_their_threat_from_their_input(cartpole_run):
    import acoe

    agent = acoe.load(cartpole_run, device="cpu")
    victim = agent.victim()
    assert victim.input.shape == (4,) and victim.pixels is False
    assert (victim.low, victim.high) == agent.input_bounds() == (agent.input.low, agent.input.high)
    x = torch.randn(8, 4)
    for units in ("policy", "raw"):
        a, v = agent.threat(0.2, units), victim.threat(0.2, units)
        assert (a.eps, a.units, v.eps, v.units) == (0.2, units, 0.2, units)
        torch.testing.assert_close(a.box(x), v.box(x))
    # the keywords of callers not yet on PolicyInput still build one
    from acoe.policy.victim import Victim

    old = Victim(agent.model, pixels=False, low=-1.0, high=1.0)
    old.raw_scale = np.full(4, 2.0, np.float32)
    assert (old.input.low, old.input.high, old.pixels) == (-1.0, 1.0, False)
    torch.testing.assert_close(old.threat(0.1, "raw").radius_like(x), torch.full((1, 4), 0.2))
