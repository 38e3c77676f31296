"""Batches of action distributions and the KL divergence between them (nats).

A policy's action distribution at B inputs is a diagonal Gaussian (`mean`, `log_std` ``[B, A]``)
or a categorical (`logits` ``[B, A]``). Beliefs, attacks and the training-time terms all compare
distributions through `kl`; this module depends on torch only.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F


@dataclass
class ActionDist:
    """A batch of action distributions: diagonal Gaussian (`mean`, `log_std` ``[B, A]``) or
    categorical (`logits` ``[B, A]``)."""

    mean: torch.Tensor | None = None
    log_std: torch.Tensor | None = None
    logits: torch.Tensor | None = None

    @property
    def is_gaussian(self) -> bool:
        return self.mean is not None

    def to(self, dtype: torch.dtype) -> ActionDist:
        cast = lambda t: None if t is None else t.to(dtype)  # noqa: E731
        return ActionDist(cast(self.mean), cast(self.log_std), cast(self.logits))

    def detach(self) -> ActionDist:
        det = lambda t: None if t is None else t.detach()  # noqa: E731
        return ActionDist(det(self.mean), det(self.log_std), det(self.logits))

    def rows(self, index: torch.Tensor) -> ActionDist:
        """The distributions of the batch rows `index` (a LongTensor)."""
        pick = lambda t: None if t is None else t[index]  # noqa: E731
        return ActionDist(pick(self.mean), pick(self.log_std), pick(self.logits))

    def repeat_rows(self, n: int) -> ActionDist:
        """Each row repeated `n` times in place (row-major): ``[B·n, A]``."""
        rep = lambda t: None if t is None else t.repeat_interleave(n, 0)  # noqa: E731
        return ActionDist(rep(self.mean), rep(self.log_std), rep(self.logits))


def kl(p: ActionDist, q: ActionDist) -> torch.Tensor:
    """KL(p ‖ q) per batch row ``[B]`` (nats), written without cancelling O(1) terms.

    Gaussian: Σ_a [log σq − log σp + ½·expm1(2(log σp − log σq)) + (μp − μq)² / (2σq²)].
    Categorical: Σ_a p_a (log p_a − log q_a).
    """
    if p.is_gaussian:
        assert p.mean is not None and p.log_std is not None and q.mean is not None and q.log_std is not None
        d = p.log_std - q.log_std
        return (-d + 0.5 * torch.expm1(2 * d) + 0.5 * ((p.mean - q.mean) / q.log_std.exp()) ** 2).sum(-1)
    assert p.logits is not None and q.logits is not None
    lp, lq = F.log_softmax(p.logits, -1), F.log_softmax(q.logits, -1)
    return (lp.exp() * (lp - lq)).sum(-1)
