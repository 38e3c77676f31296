"""Signed-gradient ascent of an objective inside a threat model's feasible set.

`signed_ascent(f, x, threat, steps, step_size, generator)` maximizes f(x̃) ``[B]`` over the ball
around the policy inputs `x` ``[B, *obs]`` (and inside the input bounds) by projected
signed-gradient steps, optionally with stochastic-gradient Langevin noise; the attacks, the A3B
surrogate and the training-time smoothness term all use it. `threat` is anything with the
`ThreatModel` methods ``box(x)`` and ``sample(x, generator)`` (and ``project(x̃, x)`` and a
``norm`` other than ``linf`` for an L2 or L1 ball); step sizes are in policy-input units (a
float, or a per-coordinate tensor for a per-dimension ball). The step follows the ball's norm
(`steepest`): the gradient's sign in L∞, the gradient scaled to unit length in L2, and in L1
the sparse sign step of Tramèr & Boneh's SLIDE — the sign on the `L1_TOP` fraction of
coordinates with the largest |∇f| (at least one), each moved α/k so the step's L1 length is α.
Depends on torch only.
"""

from __future__ import annotations

import math

import torch

from ..core.errors import AcoeError

STARTS = ("ball", "one-step", "step-uniform", "clean")


def start_point(threat, x: torch.Tensor, start: str, step_size, generator: torch.Generator) -> torch.Tensor:
    """The first iterate ``[B, *obs]`` (before projection) of an ascent from `x`.

    ``ball``: uniform in the feasible set; ``one-step``: x ± one step per coordinate, the sign
    drawn at random (SA-PPO's MAD); ``step-uniform``: x + U(−step, step) (SA-PPO's critic
    attack); ``clean``: x itself. `step_size` is a float or a tensor broadcastable to `x`.
    """
    if start == "ball":
        return threat.sample(x, generator)
    if start == "clean":
        return x.clone()
    u = torch.rand(x.shape, generator=generator, dtype=x.dtype).to(x.device)
    alpha = torch.as_tensor(step_size, dtype=x.dtype, device=x.device)
    if start == "one-step":
        return x + torch.where(u < 0.5, -alpha, alpha)
    if start == "step-uniform":
        return x + (2 * u - 1) * alpha
    raise AcoeError(f"unknown start '{start}' (use {', '.join(STARTS)})")


#: With `rowwise`, stopped rows leave the batch once they are at least this fraction of it (a
#: smaller batch then pays for the gather); until then they repeat their fixed point.
DROP_FRACTION = 1 / 16


def signed_ascent(
    f,
    x: torch.Tensor,
    threat,
    steps: int,
    step_size,
    generator: torch.Generator,
    random_start: bool = True,
    noise: float = 0.0,
    rowwise: bool = False,
    start: str | None = None,
    keep_best: bool = True,
    value_and_grad=None,
) -> torch.Tensor:
    """Maximize f over the feasible set around `x` ``[B, *obs]``.

    Step i: x̃ ← Π(x̃ + α·sign(∇f + noise·√(2α)/(i+2)·ξ)), ξ ~ N(0, I) — stochastic-gradient
    Langevin noise with a decaying scale when noise > 0 (the peers' MAD uses noise = 1). The
    step α (policy-input units) is a float or a per-coordinate tensor broadcastable to `x`
    (a per-dimension ball). `start` names the first iterate (see `start_point`; default
    ``ball``, or ``clean`` when `random_start` is false). With `keep_best` (default) the result
    is, per row, the best iterate seen — so more steps never give a weaker objective value;
    without it, the last iterate (the peers' recipes).

    With `rowwise`, f is called as f(x̃_rows, rows) on the rows `rows` (a LongTensor; the same
    tensor object from call to call until the rows change) only, and without noise a row whose
    step left it where it was (a fixed point of the update: every coordinate at a face of the
    box it is pushed against, or with zero gradient) is dropped — as soon as the stopped rows
    are `DROP_FRACTION` of the batch, or all of it — since every later step would repeat it:
    the same result for fewer evaluations, as long as a row's value does not depend on the
    batch it is in. That holds only up to the last bits: on an AVX-512 CPU with MKL a matrix
    product's rows can differ in their last bits when the row count is not a multiple of 4,
    and GPU kernels chosen by batch size may differ too; a run stays deterministic (the same
    rows drop at the same steps every time), but it is not bit for bit the undropped search.

    `value_and_grad(x̃) → (f(x̃) [B], ∇f(x̃))`, where given, stands in for f and autograd (an
    objective differentiated by hand, see `mlp_backprop`); with `rowwise` it is called as
    value_and_grad(x̃_rows, rows), as f is. Without `keep_best` its value is never read (it may be
    None).
    """
    start = start or ("ball" if random_start else "clean")
    alpha = torch.as_tensor(step_size, dtype=x.dtype, device=x.device)
    per_row = alpha.dim() == x.dim() and alpha.dim() > 0 and alpha.shape[0] == len(x) and len(x) > 1
    lo, hi = threat.box(x)
    norm = getattr(threat, "norm", "linf")
    anchor = x  # the clean inputs of the rows still running (an L2/L1 projection needs them)
    xa = start_point(threat, x, start, alpha, generator)
    xa = torch.minimum(torch.maximum(xa, lo), hi) if norm == "linf" else threat.project(xa, x)
    objective = f if rowwise else (lambda v, rows: f(v))  # without rowwise every row stays in
    drop = rowwise and noise == 0
    # The state of the rows still running, `rows` their indices into x: iterate, box, step,
    # best iterate and its value (float64). Rows that leave are written to `out` as they go.
    rows = torch.arange(len(x), device=x.device)
    a = alpha
    best, best_val = xa, torch.full(x.shape[:1], -math.inf, dtype=torch.float64, device=x.device)
    out = None
    keep = (-1,) + (1,) * (x.dim() - 1)  # a row mask's shape against an iterate's
    langevin = _langevin_scale(noise, alpha)  # the step never changes with noise (no rows drop)
    with torch.enable_grad():  # an attack called inside no_grad still needs its gradients
        for i in range(steps + 1):
            if i == steps and not keep_best:
                break
            if value_and_grad is not None:
                val, grad = value_and_grad(xa, rows) if rowwise else value_and_grad(xa)
            else:
                xs = xa.detach().requires_grad_(True)
                val = objective(xs, rows)
            if keep_best:
                v = val.detach().double()
                better = v > best_val
                best, best_val = torch.where(better.view(keep), xa, best), torch.where(better, v, best_val)
            if i == steps:
                break
            if value_and_grad is None:
                (grad,) = torch.autograd.grad(val.sum(), xs)
            if norm == "linf":
                new = torch.minimum(torch.maximum(xa + a * _noisy(grad, noise, a, i, generator, langevin), lo), hi)
            else:
                new = threat.project(xa + a * steepest(_langevin(grad, noise, a, i, generator, langevin), norm), anchor)
            if drop:
                moved = (new != xa).flatten(1).any(1)
                running = int(moved.sum())
                if running == 0 or len(rows) - running >= DROP_FRACTION * len(rows):
                    if out is None:
                        out = torch.empty_like(xa)
                    stop = ~moved  # a stopped row's last iterate is where it stopped
                    out[rows[stop]] = (best if keep_best else new)[stop]
                    if running == 0:
                        return out
                    rows, new, lo, hi, anchor = rows[moved], new[moved], lo[moved], hi[moved], anchor[moved]
                    best, best_val = best[moved], best_val[moved]
                    if per_row:
                        a = a[moved]
            xa = new
    result = best if keep_best else xa
    if out is None:
        return result
    out[rows] = result
    return out


def _langevin_scale(noise: float, alpha: torch.Tensor):
    """noise·√(2α): the Langevin noise's scale before its 1/(i+2) decay (None without noise)."""
    if not noise > 0:
        return None
    return noise * (math.sqrt(2 * float(alpha)) if alpha.dim() == 0 else torch.sqrt(2 * alpha))


def _noisy(
    grad: torch.Tensor, noise: float, alpha: torch.Tensor, i: int, generator: torch.Generator, langevin=None
) -> torch.Tensor:
    """sign(∇f + Langevin noise of step i); `alpha` the step size (scalar or per coordinate);
    `langevin` its `_langevin_scale`, where the caller computed it once for every step."""
    return _langevin(grad, noise, alpha, i, generator, langevin).sign()


def _langevin(
    grad: torch.Tensor, noise: float, alpha: torch.Tensor, i: int, generator: torch.Generator, langevin=None
) -> torch.Tensor:
    """∇f plus the Langevin noise of step i (∇f itself without noise); arguments as `_noisy`'s."""
    if noise > 0:
        xi = torch.randn(grad.shape, generator=generator, dtype=grad.dtype).to(grad.device)
        scale = _langevin_scale(noise, alpha) if langevin is None else langevin
        grad = grad + scale / (i + 2) * xi
    return grad


#: The fraction of coordinates an L1 step moves (the largest |∇f|; at least one).
L1_TOP = 0.1


def steepest(grad: torch.Tensor, norm: str) -> torch.Tensor:
    """The unit step ``[B, *obs]`` along each row of `grad` in `norm` (see the module docstring):
    ``linf`` sign(g); ``l2`` g / ‖g‖₂; ``l1`` sign(g)/k on the k = ⌈`L1_TOP`·d⌉ coordinates of
    largest |g|, 0 elsewhere. A zero gradient gives a zero step."""
    if norm == "linf":
        return grad.sign()
    flat = grad.flatten(1)
    if norm == "l2":
        length = flat.norm(dim=1, keepdim=True)
        return (flat / length.clamp_min(torch.finfo(flat.dtype).tiny)).view_as(grad)
    if norm != "l1":
        raise AcoeError(f"unknown norm '{norm}' (use linf, l2, l1)")
    k = max(1, math.ceil(L1_TOP * flat.shape[1]))
    top = flat.abs().topk(k, dim=1).indices
    step = torch.zeros_like(flat).scatter_(1, top, flat.gather(1, top).sign() / k)
    return step.view_as(grad)
