"""Three small imitation policies (BC-MLP, ACT-style chunking transformer, DDPM/DDIM chunk policy).

All map the current state to actions: BC-MLP to the current action, the other two to an action
chunk of ``chunk`` steps (``a[t:t+chunk]``, the last action repeated past the episode end, as
ACT pads). Inputs and targets are z-scored (see :func:`train_policy`). Everything is seeded and runs with
``torch.use_deterministic_algorithms(True)`` on the CPU.

References: BC as supervised regression (Pomerleau 1989); ACT, Zhao et al. (2023) "Learning
Fine-Grained Bimanual Manipulation with Low-Cost Hardware" (action chunking with a transformer;
ours has no CVAE latent and a state-only input); Diffusion Policy, Chi et al. (2023) (DDPM
training, Ho et al. 2020; DDIM sampling, Song et al. 2021).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

POLICIES = ("bc_mlp", "act", "diffusion")


@dataclass(frozen=True)
class PolicyConfig:
    """Model and optimiser sizes shared by the experiments (tiny, for 2 CPU cores)."""

    hidden: int = 128
    d_model: int = 64
    n_layers: int = 2
    n_heads: int = 4
    chunk: int = 10
    diffusion_steps: int = 20
    ddim_steps: int = 10
    batch_size: int = 256
    learning_rate: float = 1e-3


@dataclass(frozen=True)
class Episodes:
    """Flat per-step arrays plus offsets (episode i is rows offsets[i]:offsets[i+1])."""

    state: NDArray[np.float32]
    action: NDArray[np.float32]
    offsets: NDArray[np.int64]

    @property
    def n_steps(self) -> int:
        return int(self.offsets[-1])


def chunk_rows(offsets: NDArray[np.int64], chunk: int) -> NDArray[np.int64]:
    """Row index of ``a[t + j]`` for every step t and j < chunk, clamped to t's episode end.

    Returns shape (n_steps, chunk).
    """
    lengths = np.diff(offsets)
    rows = np.arange(int(offsets[-1]), dtype=np.int64)
    last = np.repeat(offsets[1:] - 1, lengths)
    return np.minimum(rows[:, None] + np.arange(chunk)[None, :], last[:, None])


def configure_torch(threads: int) -> None:
    """Deterministic CPU torch with ``threads`` intra-op threads."""
    import torch

    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(True)


def _build(kind: str, n_state: int, n_action: int, config: PolicyConfig):
    import torch
    from torch import nn

    h = config.hidden
    if kind == "bc_mlp":
        return nn.Sequential(
            nn.Linear(n_state, h), nn.ReLU(), nn.Linear(h, h), nn.ReLU(), nn.Linear(h, n_action)
        )
    if kind == "act":

        class ChunkTransformer(nn.Module):
            def __init__(self) -> None:
                super().__init__()
                d = config.d_model
                self.embed = nn.Linear(n_state, d)
                self.queries = nn.Parameter(torch.randn(config.chunk, d) * 0.02)
                layer = nn.TransformerEncoderLayer(
                    d, config.n_heads, 2 * d, dropout=0.0, batch_first=True, norm_first=True
                )
                self.encoder = nn.TransformerEncoder(
                    layer, config.n_layers, enable_nested_tensor=False
                )
                self.head = nn.Linear(d, n_action)

            def forward(self, state: torch.Tensor) -> torch.Tensor:
                token = self.embed(state)[:, None, :]
                queries = self.queries[None].expand(state.shape[0], -1, -1) + token
                out = self.encoder(torch.cat([token, queries], dim=1))
                return self.head(out[:, 1:, :]).reshape(state.shape[0], -1)

        return ChunkTransformer()

    class Denoiser(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            n_chunk = n_action * config.chunk
            self.net = nn.Sequential(
                nn.Linear(n_chunk + n_state + 16, 2 * h),
                nn.SiLU(),
                nn.Linear(2 * h, 2 * h),
                nn.SiLU(),
                nn.Linear(2 * h, n_chunk),
            )

        def forward(
            self, noisy: torch.Tensor, state: torch.Tensor, t: torch.Tensor
        ) -> torch.Tensor:
            freqs = torch.exp(torch.arange(8, dtype=torch.float32) * (-math.log(100.0) / 8))
            angle = t[:, None].float() * freqs[None, :]
            return self.net(torch.cat([noisy, state, angle.sin(), angle.cos()], dim=1))

    return Denoiser()


def _alphas_bar(n_steps: int):
    """Cosine noise schedule (Nichol & Dhariwal 2021): cumulative alpha, shape (n_steps,)."""
    import torch

    s = 0.008
    x = torch.linspace(0, n_steps, n_steps + 1, dtype=torch.float64)
    f = torch.cos(((x / n_steps) + s) / (1 + s) * math.pi / 2) ** 2
    alphas_bar = (f / f[0])[1:]
    return alphas_bar.clamp(min=1e-4).float()


@dataclass
class TrainedPolicy:
    """A trained model plus the normalisation it was trained with."""

    kind: str
    model: object
    state_mean: NDArray[np.float32]
    state_std: NDArray[np.float32]
    action_mean: NDArray[np.float32]
    action_std: NDArray[np.float32]
    config: PolicyConfig
    n_action: int


def _standardize(values: NDArray) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    mean = values.mean(axis=0).astype(np.float32)
    std = values.std(axis=0).astype(np.float32)
    return mean, np.where(std > 1e-6, std, 1.0).astype(np.float32)


def train_policy(
    kind: str,
    data: Episodes,
    *,
    n_gradient_steps: int,
    seed: int,
    config: PolicyConfig,
    normalization: Episodes | None = None,
) -> TrainedPolicy:
    """Train policy ``kind`` for ``n_gradient_steps`` Adam steps on ``data``.

    Mini-batches of ``config.batch_size`` steps are drawn uniformly with replacement from a
    generator seeded by ``seed``; the weights are initialised from ``seed`` too (the same
    initial weights for every method of one seed, so method comparisons are paired).
    Inputs and targets are z-scored with the statistics of ``normalization`` (default:
    ``data``); the experiments pass the whole eligible pool, so every method of a seed shares
    one normalisation and a tiny subset cannot lose by a degenerate per-dimension spread.
    """
    import torch

    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    n_action = data.action.shape[1]
    stats_source = data if normalization is None else normalization
    state_mean, state_std = _standardize(stats_source.state)
    action_mean, action_std = _standardize(stats_source.action)
    state = torch.from_numpy((data.state - state_mean) / state_std)
    action = torch.from_numpy((data.action - action_mean) / action_std)
    chunk = 1 if kind == "bc_mlp" else config.chunk
    targets = action[torch.from_numpy(chunk_rows(data.offsets, chunk))].reshape(data.n_steps, -1)
    model = _build(kind, state.shape[1], n_action, config)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
    alphas_bar = _alphas_bar(config.diffusion_steps)
    model.train()
    for _ in range(n_gradient_steps):
        index = torch.randint(0, data.n_steps, (config.batch_size,), generator=generator)
        if kind == "diffusion":
            t = torch.randint(0, config.diffusion_steps, (index.shape[0],), generator=generator)
            noise = torch.randn(targets[index].shape, generator=generator)
            a_bar = alphas_bar[t][:, None]
            noisy = a_bar.sqrt() * targets[index] + (1 - a_bar).sqrt() * noise
            loss = torch.mean((model(noisy, state[index], t) - targets[index]) ** 2)
        else:
            loss = torch.mean((model(state[index]) - targets[index]) ** 2)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    model.eval()
    return TrainedPolicy(
        kind, model, state_mean, state_std, action_mean, action_std, config, n_action
    )


def predict(policy: TrainedPolicy, state: NDArray, *, seed: int = 0) -> NDArray[np.float32]:
    """Predicted actions in source units: shape (n, chunk, n_action) (chunk 1 for BC-MLP).

    The diffusion policy samples with deterministic DDIM (eta = 0) from noise seeded by
    ``seed``, over ``ddim_steps`` evenly spaced steps of its training schedule. The denoiser predicts the clean
    chunk (Diffusion Policy's ``prediction_type="sample"``), which stays stable with 20 steps.
    """
    import torch

    config = policy.config
    x = torch.from_numpy(((state - policy.state_mean) / policy.state_std).astype(np.float32))
    with torch.no_grad():
        if policy.kind == "diffusion":
            out = _ddim_sample(policy.model, x, policy.n_action * config.chunk, config, seed)
        else:
            out = policy.model(x)
    chunk = 1 if policy.kind == "bc_mlp" else config.chunk
    out = out.numpy().reshape(state.shape[0], chunk, policy.n_action)
    return out * policy.action_std + policy.action_mean


def _ddim_sample(model, state, n_out: int, config: PolicyConfig, seed: int):
    import torch

    alphas_bar = _alphas_bar(config.diffusion_steps)
    steps = np.linspace(config.diffusion_steps - 1, 0, config.ddim_steps).round().astype(int)
    generator = torch.Generator().manual_seed(seed)
    x = torch.randn((state.shape[0], n_out), generator=generator)
    for i, t in enumerate(steps):
        a_bar = alphas_bar[t]
        x0 = model(x, state, torch.full((state.shape[0],), int(t))).clamp(-6.0, 6.0)
        eps = (x - a_bar.sqrt() * x0) / (1 - a_bar).sqrt()
        if i + 1 == len(steps):
            x = x0
        else:
            a_prev = alphas_bar[steps[i + 1]]
            x = a_prev.sqrt() * x0 + (1 - a_prev).sqrt() * eps
    return x


def heldout_mse(
    policy: TrainedPolicy, heldout: Episodes, *, reference_std: NDArray, stride: int = 1
) -> float:
    """Mean squared action error on held-out steps, in units of ``reference_std`` per dimension.

    Every ``stride``-th held-out step is scored; chunk policies are scored over the whole
    predicted chunk against the true (end-padded) chunk.
    """
    chunk = 1 if policy.kind == "bc_mlp" else policy.config.chunk
    rows = np.arange(0, heldout.n_steps, stride)
    truth = heldout.action[chunk_rows(heldout.offsets, chunk)[rows]]
    predicted = predict(policy, heldout.state[rows])
    error = (predicted - truth) / np.asarray(reference_std, dtype=np.float32)
    return float(np.mean(error.astype(np.float64) ** 2))
