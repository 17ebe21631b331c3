"""Deterministic weight initialisation from a ``torch.Generator`` (never the global RNG)."""

from __future__ import annotations

import math

import torch
from torch import nn


@torch.no_grad()
def init_weights(module: nn.Module, generator: torch.Generator) -> nn.Module:
    """Re-initialise every parameter of ``module`` from ``generator``.

    Linear/conv layers: PyTorch's default (Kaiming-uniform weights, uniform biases in
    ±1/√fan_in); embeddings: N(0, 0.02); normalisation layers: weight 1, bias 0; any other
    parameter: N(0, 0.02).
    """
    done: set[int] = set()
    for sub in module.modules():
        if isinstance(sub, nn.Linear | nn.Conv1d | nn.ConvTranspose1d):
            nn.init.kaiming_uniform_(sub.weight, a=math.sqrt(5), generator=generator)
            if sub.bias is not None:
                fan_in = sub.weight.shape[1] * (sub.weight[0, 0].numel())
                bound = 1.0 / math.sqrt(fan_in) if fan_in > 0 else 0.0
                nn.init.uniform_(sub.bias, -bound, bound, generator=generator)
        elif isinstance(sub, nn.Embedding):
            nn.init.normal_(sub.weight, 0.0, 0.02, generator=generator)
        elif "norm" in type(sub).__name__.lower():
            for name, param in sub.named_parameters(recurse=False):
                param.fill_(1.0 if name == "weight" else 0.0)
        else:
            continue
        done.update(id(p) for p in sub.parameters(recurse=False))
    for param in module.parameters():
        if id(param) not in done:
            nn.init.normal_(param, 0.0, 0.02, generator=generator)
    return module
