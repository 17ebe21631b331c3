"""DP and LC-DP: a conditional 1-D UNet noise predictor with a DDPM schedule.

L_DP = E ‖ε − ε_θ(a^k, k | s)‖²,  a^k = √ᾱ_k a⁰ + √(1 − ᾱ_k) ε             (Eq. L_DP)
â⁰ = a^k / √ᾱ_k − √(1 − ᾱ_k)/√ᾱ_k · ε_θ(a^k, k | s)                       (Eq. one-step â⁰)
LC-DP: L_DP + λ [E ω^k ℓ(s, â⁰) − sg(E ω^k ℓ(s, a^E))]_+,  ω^k = ᾱ_k/(1 − ᾱ_k)  (Eq. L̃_LC)

Shapes: observations (B, T_o, O) flattened to the condition, action sequences (B, T_p, A) in
[-1, 1]; the critique applies to the first action of the sequence, a_t, paired with s_t.
Sampling: the full DDPM reverse process or DDIM with few steps (``sampler="ddim"``).
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import math
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from lcgym_algos.base import GradientLearner
from lcgym_algos.config import CritiqueConfig, LearnerConfig
from lcgym_algos.data import Normalizer, TransitionData, normalized_batch
from lcgym_algos.evaluation import PlanningSession
from lcgym_algos.fields import fraction, one_of, positive
from lcgym_algos.init import init_weights
from lcgym_algos.schedule import EMA


class DDPMSchedule(nn.Module):
    """Squared-cosine ᾱ schedule (betas capped at 0.999) over K steps, indices 0 … K−1."""

    def __init__(self, steps: int = 100) -> None:
        super().__init__()

        def alpha_bar(t: float) -> float:
            return math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2

        betas = [
            min(1 - alpha_bar((i + 1) / steps) / alpha_bar(i / steps), 0.999) for i in range(steps)
        ]
        betas_t = torch.tensor(betas, dtype=torch.float64)
        alphas_cumprod = torch.cumprod(1.0 - betas_t, dim=0)
        self.steps = steps
        self.register_buffer("betas", betas_t.float())
        self.register_buffer("alphas_cumprod", alphas_cumprod.float())

    def _ab(self, k: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        return self.alphas_cumprod[k].view(-1, *([1] * (like.dim() - 1)))

    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
        """a^k = √ᾱ_k a⁰ + √(1 − ᾱ_k) ε."""
        ab = self._ab(k, x0)
        return ab.sqrt() * x0 + (1 - ab).sqrt() * noise

    def reconstruct(self, xk: torch.Tensor, eps: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
        """One-step â⁰ = a^k/√ᾱ_k − √(1 − ᾱ_k)/√ᾱ_k · ε̂."""
        ab = self._ab(k, xk)
        return xk / ab.sqrt() - (1 - ab).sqrt() / ab.sqrt() * eps

    def omega(self, k: torch.Tensor) -> torch.Tensor:
        """ω^k = ᾱ_k / (1 − ᾱ_k), shape (B,)."""
        ab = self.alphas_cumprod[k]
        return ab / (1 - ab)

    def ddpm_step(
        self, xk: torch.Tensor, eps: torch.Tensor, k: int, generator: torch.Generator
    ) -> torch.Tensor:
        """x_{k−1} from the DDPM posterior q(x_{k−1} | x_k, x̂⁰), x̂⁰ clipped to [−1, 1]."""
        ab = self.alphas_cumprod[k]
        ab_prev = self.alphas_cumprod[k - 1] if k > 0 else torch.ones_like(ab)
        beta = self.betas[k]
        x0 = ((xk - (1 - ab).sqrt() * eps) / ab.sqrt()).clamp(-1, 1)
        mean = (ab_prev.sqrt() * beta / (1 - ab)) * x0 + (
            (1 - beta).sqrt() * (1 - ab_prev) / (1 - ab)
        ) * xk
        if k == 0:
            return mean
        variance = beta * (1 - ab_prev) / (1 - ab)
        noise = row_noise(xk.shape, generator).to(xk.device)
        return mean + variance.clamp_min(1e-20).sqrt() * noise

    def ddim_step(self, xk: torch.Tensor, eps: torch.Tensor, k: int, k_prev: int) -> torch.Tensor:
        """Deterministic DDIM (η = 0) jump from step k to k_prev (−1 = clean)."""
        ab = self.alphas_cumprod[k]
        ab_prev = self.alphas_cumprod[k_prev] if k_prev >= 0 else torch.ones_like(ab)
        x0 = ((xk - (1 - ab).sqrt() * eps) / ab.sqrt()).clamp(-1, 1)
        eps = (xk - ab.sqrt() * x0) / (1 - ab).sqrt()
        return ab_prev.sqrt() * x0 + (1 - ab_prev).sqrt() * eps


def row_noise(shape: tuple[int, ...] | torch.Size, generator: torch.Generator) -> torch.Tensor:
    """N(0, I) of ``shape`` drawn row by row, so row i does not depend on the batch size."""
    return torch.stack(
        [torch.randn(tuple(shape[1:]), generator=generator) for _ in range(shape[0])]
    )


class SinusoidalEmbedding(nn.Module):
    def __init__(self, dim: int) -> None:
        super().__init__()
        self.dim = dim

    def forward(self, k: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freqs = torch.exp(-math.log(10000) * torch.arange(half, device=k.device) / (half - 1))
        angles = k.float()[:, None] * freqs[None]
        return torch.cat([angles.sin(), angles.cos()], dim=-1)


def _check_plain(conv: nn.Conv1d | nn.ConvTranspose1d) -> None:
    if isinstance(conv.padding, str):
        raise ValueError(f"padding={conv.padding!r}: give the padding as a number")
    if conv.groups != 1 or conv.dilation != (1,) or conv.padding_mode != "zeros":
        raise ValueError("only ungrouped, undilated, zero-padded convolutions")
    if isinstance(conv, nn.ConvTranspose1d) and conv.output_padding != (0,):
        raise ValueError("only transposed convolutions without output padding")


class UnfoldConv1d(nn.Conv1d):
    """``nn.Conv1d`` computed as one matrix product over unfolded windows (im2col).

    Same parameters, initialisation and state dict as ``nn.Conv1d``; the sums are ordered
    differently (outputs agree to ~1e-7). Why: the UNet's sequences are 1-4 steps long, where
    oneDNN's per-call cost dominates; one ``F.linear`` per convolution makes a cpu-v2 DP update
    and planned action ~1.4x faster on a CPU core, 2.7x / 1.8x at the paper's channels
    (docs/results/perf.md, "DP's UNet").
    Shapes: batched only, (B, C_in, L) → (B, C_out, L_out).
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        _check_plain(self)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        (kernel,), (stride,), (pad,) = self.kernel_size, self.stride, self.padding
        x = F.pad(x, (pad, pad)) if pad else x
        windows = x.unfold(2, kernel, stride).transpose(1, 2).flatten(2)  # (B, L_out, C_in·k)
        return F.linear(windows, self.weight.flatten(1), self.bias).transpose(1, 2)


class FoldConvTranspose1d(nn.ConvTranspose1d):
    """``nn.ConvTranspose1d`` as one matrix product and an overlap-add (``F.fold``, col2im);
    same parameters and state dict, see :class:`UnfoldConv1d`. (B, C_in, L) → (B, C_out, L_out).
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        _check_plain(self)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        (kernel,), (stride,), (pad,) = self.kernel_size, self.stride, self.padding
        length = (x.shape[2] - 1) * stride + kernel
        columns = F.linear(x.transpose(1, 2), self.weight.flatten(1).t())  # (B, L, C_out·k)
        full = F.fold(columns.transpose(1, 2), (1, length), (1, kernel), stride=(1, stride))
        out = full[:, :, 0, pad : length - pad]
        return out + self.bias[None, :, None] if self.bias is not None else out


def torch_convolutions(module: nn.Module) -> int:
    """Turn ``module``'s im2col convolutions back into torch's, in place (the subclasses add
    no state): the UNet before 2026-12-25, for side-by-side checks; how many it turned."""
    turned = 0
    for sub in module.modules():
        if isinstance(sub, UnfoldConv1d | FoldConvTranspose1d):
            sub.__class__ = type(sub).__bases__[0]
            turned += 1
    return turned


class ConvBlock(nn.Sequential):
    def __init__(self, cin: int, cout: int, kernel: int, groups: int) -> None:
        super().__init__(
            UnfoldConv1d(cin, cout, kernel, padding=kernel // 2),
            nn.GroupNorm(groups, cout),
            nn.Mish(),
        )


class ResidualBlock(nn.Module):
    """Two conv blocks with FiLM conditioning (scale, bias from the condition) and a skip."""

    def __init__(self, cin: int, cout: int, cond_dim: int, kernel: int, groups: int) -> None:
        super().__init__()
        self.first = ConvBlock(cin, cout, kernel, groups)
        self.second = ConvBlock(cout, cout, kernel, groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * cout))
        self.skip = UnfoldConv1d(cin, cout, 1) if cin != cout else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        scale, bias = self.film(cond)[:, :, None].chunk(2, dim=1)
        return self.second(scale * self.first(x) + bias) + self.skip(x)


class ConditionalUnet1D(nn.Module):
    """ε_θ(a^k, k | s): a 1-D UNet over the action sequence (B, T_p, A) → (B, T_p, A)."""

    def __init__(
        self,
        act_dim: int,
        cond_dim: int,
        dims: tuple[int, ...] = (256, 512, 1024),
        kernel: int = 5,
        groups: int = 8,
        step_embed: int = 128,
    ) -> None:
        super().__init__()
        self.step_embedding = nn.Sequential(
            SinusoidalEmbedding(step_embed),
            nn.Linear(step_embed, 4 * step_embed),
            nn.Mish(),
            nn.Linear(4 * step_embed, step_embed),
        )
        cond = step_embed + cond_dim
        channels = [act_dim, *dims]
        pairs = list(itertools.pairwise(channels))
        self.down = nn.ModuleList()
        for i, (cin, cout) in enumerate(pairs):
            last = i == len(pairs) - 1
            self.down.append(
                nn.ModuleList(
                    [
                        ResidualBlock(cin, cout, cond, kernel, groups),
                        ResidualBlock(cout, cout, cond, kernel, groups),
                        UnfoldConv1d(cout, cout, 3, 2, 1) if not last else nn.Identity(),
                    ]
                )
            )
        self.mid = nn.ModuleList(
            [ResidualBlock(dims[-1], dims[-1], cond, kernel, groups) for _ in range(2)]
        )
        self.up = nn.ModuleList()
        for cin, cout in reversed(pairs[1:]):
            self.up.append(
                nn.ModuleList(
                    [
                        ResidualBlock(2 * cout, cin, cond, kernel, groups),
                        ResidualBlock(cin, cin, cond, kernel, groups),
                        FoldConvTranspose1d(cin, cin, 4, 2, 1),
                    ]
                )
            )
        self.head = nn.Sequential(
            ConvBlock(dims[0], dims[0], kernel, groups), UnfoldConv1d(dims[0], act_dim, 1)
        )

    def forward(self, x: torch.Tensor, k: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """ε̂ for noisy sequences x (B, T_p, A), steps k (B,), conditions cond (B, C)."""
        h = x.transpose(1, 2)
        c = torch.cat([self.step_embedding(k), cond], dim=-1)
        skips = []
        for first, second, down in self.down:
            h = second(first(h, c), c)
            skips.append(h)
            h = down(h)
        for block in self.mid:
            h = block(h, c)
        for first, second, up in self.up:
            h = torch.cat([h, skips.pop()], dim=1)
            h = up(second(first(h, c), c))
        return self.head(h).transpose(1, 2)


@dataclasses.dataclass
class DPConfig(LearnerConfig):
    """Diffusion policy (paper: UNet [256, 512, 1024], batch 256, 1001 epochs; lr per task).

    Attributes:
        dims: UNet channel sizes per level.
        kernel: convolution kernel size.
        diffusion_steps: K of the DDPM schedule.
        obs_horizon: observations the policy conditions on (s_{t−T_o+1} … s_t).
        pred_horizon: actions it predicts (a_t … a_{t+T_p−1}); must divide by 2^(levels−1).
        action_horizon: predicted actions executed before replanning at evaluation.
        sampler: ``"ddpm"`` (full reverse process) or ``"ddim"`` (fast, deterministic).
        sample_steps: DDIM steps.
        ema: act with an exponential moving average of the weights (Chi et al.'s recipe; the
            paper's DP family does not state one, so it is off by default).
        ema_power / ema_max_decay: its warm-up decay 1 − (1 + k)^(−power), capped (0.75, 0.9999).
    """

    dims: tuple[int, ...] = (256, 512, 1024)
    kernel: int = positive(5)
    diffusion_steps: int = positive(100)
    obs_horizon: int = positive(1)
    pred_horizon: int = positive(4)
    action_horizon: int = positive(1)
    sampler: str = one_of("ddim", ("ddpm", "ddim"))
    sample_steps: int = positive(10)
    batch_size: int = positive(256)
    ema: bool = False
    ema_power: float = 0.75
    ema_max_decay: float = fraction(0.9999, closed=True)

    def check(self, prefix: str = "") -> None:
        """Also: the UNet halves ``pred_horizon`` at each of its levels below the first."""
        super().check(prefix)
        levels = len(self.dims) - 1
        if self.pred_horizon % (2**levels):
            raise ValueError(
                f"{prefix}pred_horizon={self.pred_horizon}: must be divisible by 2^{levels} "
                f"for a UNet with {len(self.dims)} levels"
            )


@dataclasses.dataclass
class LCDPConfig(CritiqueConfig, DPConfig):
    """LC-DP (and -reward / -classifier): DP's policy with the critique of its critic."""


def sequence_index(episode: torch.Tensor, offsets: range) -> torch.Tensor:
    """(N, len(offsets)) row indices i+o, clamped to the same episode (edge padding)."""
    n = len(episode)
    rows = torch.arange(n)[:, None] + torch.tensor(list(offsets))[None]
    rows = rows.clamp(0, n - 1)
    same = episode[rows] == episode[:, None]
    # outside the episode: repeat the nearest in-episode row (first/last step)
    first = torch.zeros(n, dtype=torch.long)
    last = torch.zeros(n, dtype=torch.long)
    starts = torch.nonzero(torch.cat([torch.tensor([True]), episode[1:] != episode[:-1]])).squeeze(
        1
    )
    ends = torch.cat([starts[1:] - 1, torch.tensor([n - 1])])
    for start, end in zip(starts.tolist(), ends.tolist(), strict=True):
        first[start : end + 1], last[start : end + 1] = start, end
    fallback = torch.where(torch.tensor(list(offsets))[None] < 0, first[:, None], last[:, None])
    return torch.where(same, rows, fallback)


class SequenceRows:
    """Rows of each step's observation history (T_o, ending at the step) and action sequence
    (T_p, starting at it), edge-padded within episodes (:func:`sequence_index`); the index of
    the last dataset seen is cached by its identity."""

    def __init__(self, obs_horizon: int, pred_horizon: int) -> None:
        self.obs_offsets = range(1 - obs_horizon, 1)
        self.action_offsets = range(pred_horizon)
        self._cache: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}

    def batch(
        self,
        data: TransitionData,
        normalizer: Normalizer,
        device: torch.device,
        index: torch.Tensor,
        fields: tuple[str, ...] = (),
    ) -> dict[str, torch.Tensor]:
        """Observation histories ``obs`` (B, T_o, O) and action sequences ``action``
        (B, T_p, A) of rows ``index``, normalized; each of ``fields`` (B, T_o, ...) along the
        history (its last entry is row ``index`` itself)."""
        key = id(data)
        if key not in self._cache:
            self._cache = {
                key: (
                    sequence_index(data.episode, self.obs_offsets),
                    sequence_index(data.episode, self.action_offsets),
                )
            }
        obs_rows, act_rows = self._cache[key]
        return normalized_batch(
            data, normalizer, device, obs_rows[index], act_rows[index], fields=fields
        )


class DPLearner(GradientLearner):
    """Diffusion policy; with ``config.critic`` it is LC-DP (or -reward/-classifier)."""

    config: DPConfig

    def build(self, obs_dim: int, act_dim: int) -> None:
        self.schedule = DDPMSchedule(self.config.diffusion_steps)
        self.model = init_weights(
            ConditionalUnet1D(
                act_dim, obs_dim * self.config.obs_horizon, self.config.dims, self.config.kernel
            ),
            self.generator,
        )
        self.optimizer = torch.optim.AdamW(
            self.model.parameters(), lr=self.config.lr, weight_decay=1e-6
        )
        self.rows = SequenceRows(self.config.obs_horizon, self.config.pred_horizon)
        self.ema: EMA | None = None
        if self.config.ema:
            self.ema = EMA(
                copy.deepcopy(self.model), self.config.ema_power, self.config.ema_max_decay
            )

    def modules(self) -> dict[str, nn.Module]:
        modules = {"model": self.model, "schedule": self.schedule}
        if self.ema is not None:
            modules["ema_model"] = self.ema.average
        return modules

    def after_update(self) -> None:
        """Fold the update into the EMA weights (update ``self.step``, 0-based)."""
        if self.ema is not None:
            self.ema.step(self.model, self.step)

    @property
    def acting_model(self) -> nn.Module:
        """The noise predictor used to plan: the EMA weights when ``config.ema``."""
        return self.ema.average if self.ema is not None else self.model

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"model": self.optimizer}

    def batch_tensors(
        self, data: TransitionData, index: torch.Tensor, kind: str = "expert"
    ) -> dict[str, torch.Tensor]:
        """Observation history ``obs`` (B, T_o, O) and action sequence ``action`` (B, T_p, A)."""
        return self.sequences(data, index)

    def sequences(
        self, data: TransitionData, index: torch.Tensor, fields: tuple[str, ...] = ()
    ) -> dict[str, torch.Tensor]:
        """:meth:`batch_tensors` of rows ``index``; each of ``fields`` (B, T_o, ...) along the
        observation history (its last entry is row ``index`` itself)."""
        assert self.normalizer is not None
        return self.rows.batch(data, self.normalizer, self.device, index, fields)

    def denoise(
        self, batch: dict[str, torch.Tensor]
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """L_DP (Eq. L_DP) of a batch and what it was computed from: (loss, a^k, ε̂, k)."""
        obs, x0 = batch["obs"], batch["action"]
        b = len(x0)
        k = torch.randint(0, self.schedule.steps, (b,), generator=self.generator).to(self.device)
        noise = torch.randn(x0.shape, generator=self.generator).to(self.device)
        xk = self.schedule.add_noise(x0, noise, k)
        eps = self.model(xk, k, obs.flatten(1))
        if eps.shape != noise.shape:
            raise RuntimeError(f"noise prediction {tuple(eps.shape)} != noise {tuple(noise.shape)}")
        return ((eps - noise) ** 2).mean(), xk, eps, k

    def losses(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """L_DP (Eq. L_DP), plus λ L̃_LC on the one-step â⁰ (Eq. L̃_LC) with a critic."""
        obs = batch["obs"]
        dp, xk, eps, k = self.denoise(batch)
        losses = {"loss": dp, "dp": dp}
        if self.critique is not None:
            a0 = self.schedule.reconstruct(xk, eps, k)[:, 0]
            omega = self.schedule.omega(k)
            state = obs[:, -1]
            lc = self.critique.loss(
                batch["index"],
                state,
                a0,
                omega,
                group=self.config.lc_group,
                microbatches=self.config.lc_microbatches,
            )
            losses.update(
                loss=dp + self.config.lc_weight * lc, lc=lc, lc_active=self.critique.active
            )
        return losses

    @torch.no_grad()
    def plan(
        self,
        obs: torch.Tensor,
        generator: torch.Generator | None = None,
        sample_steps: int | None = None,
    ) -> torch.Tensor:
        """Normalized action sequences (B, T_p, A) for normalized histories (B, T_o, O).

        The sampling noise comes from ``generator``, by default a fresh one seeded with
        ``config.seed``, so a saved and reloaded model plans identically. DDIM runs
        ``sample_steps`` steps (default ``config.sample_steps``).
        """
        generator = generator or torch.Generator().manual_seed(self.config.seed)
        b = len(obs)
        shape = (b, self.config.pred_horizon, self.task.act_dim)
        x = row_noise(shape, generator).to(self.device)
        cond = obs.flatten(1)
        steps = self.schedule.steps
        model = self.acting_model
        if self.config.sampler == "ddpm":
            for k in reversed(range(steps)):
                kk = torch.full((b,), k, device=self.device, dtype=torch.long)
                x = self.schedule.ddpm_step(x, model(x, kk, cond), k, generator)
        else:
            count = sample_steps or self.config.sample_steps
            ks = torch.linspace(steps - 1, 0, count).round().long().tolist()
            for i, k in enumerate(ks):
                kk = torch.full((b,), k, device=self.device, dtype=torch.long)
                k_prev = ks[i + 1] if i + 1 < len(ks) else -1
                x = self.schedule.ddim_step(x, model(x, kk, cond), k, k_prev)
        return x.clamp(-1, 1)

    def session(self, n_envs: int) -> PlanningSession:
        return PlanningSession(self, n_envs)

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """First planned action; a single observation is repeated as its own history."""
        history = obs[:, None].expand(-1, self.config.obs_horizon, -1)
        return self.plan(history)[:, 0]
