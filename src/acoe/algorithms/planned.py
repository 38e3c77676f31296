"""The paper's baselines that are not implemented yet: a grid spec may name them, and the report
lists them as missing instead of dropping them. Each entry disappears once its method registers."""

from .registry import planned

for _name, _label in []:
    planned(_name, _label)
