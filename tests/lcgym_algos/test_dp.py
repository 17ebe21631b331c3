"""DP's UNet convolutions: the im2col forms equal torch's convolutions."""

from __future__ import annotations

import copy

import pytest
import torch
from torch import nn

from lcgym_algos.dp import (
    ConditionalUnet1D,
    FoldConvTranspose1d,
    UnfoldConv1d,
    torch_convolutions,
)

SHAPES = [  # (C_in, C_out, kernel, stride, padding, length): every convolution of the UNet
    (4, 32, 5, 1, 2, 4),
    (32, 32, 3, 2, 1, 4),
    (64, 64, 3, 2, 1, 1),
    (32, 4, 1, 1, 0, 4),
    (7, 5, 5, 1, 2, 9),
]


def _pair(ours: nn.Module, theirs: nn.Module, x: torch.Tensor) -> None:
    theirs.load_state_dict(ours.state_dict())
    xa, xb = x.clone().requires_grad_(True), x.clone().requires_grad_(True)
    ya, yb = ours(xa), theirs(xb)
    assert ya.shape == yb.shape
    torch.testing.assert_close(ya, yb, rtol=1e-5, atol=1e-6)
    weights = torch.randn(ya.shape, generator=torch.Generator().manual_seed(1))
    (ya * weights).sum().backward()
    (yb * weights).sum().backward()
    torch.testing.assert_close(xa.grad, xb.grad, rtol=1e-5, atol=1e-6)
    for a, b in zip(ours.parameters(), theirs.parameters(), strict=True):
        torch.testing.assert_close(a.grad, b.grad, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize(("cin", "cout", "kernel", "stride", "padding", "length"), SHAPES)
def test_unfold_conv_equals_conv1d(cin, cout, kernel, stride, padding, length) -> None:
    torch.manual_seed(0)
    ours = UnfoldConv1d(cin, cout, kernel, stride, padding)
    x = torch.randn(3, cin, length, generator=torch.Generator().manual_seed(2))
    _pair(ours, nn.Conv1d(cin, cout, kernel, stride, padding), x)


@pytest.mark.parametrize(
    ("cin", "cout", "kernel", "stride", "padding", "bias", "length"),
    [(32, 32, 4, 2, 1, True, 1), (64, 64, 4, 2, 1, True, 2), (5, 3, 4, 2, 1, False, 3),
     (4, 6, 3, 1, 0, True, 2), (3, 2, 5, 3, 2, True, 4)],
)  # fmt: skip
def test_fold_conv_transpose_equals_conv_transpose1d(
    cin, cout, kernel, stride, padding, bias, length
) -> None:
    torch.manual_seed(0)
    ours = FoldConvTranspose1d(cin, cout, kernel, stride, padding, bias=bias)
    x = torch.randn(3, cin, length, generator=torch.Generator().manual_seed(2))
    _pair(ours, nn.ConvTranspose1d(cin, cout, kernel, stride, padding, bias=bias), x)


@pytest.mark.parametrize(
    ("make", "match"),
    [(lambda: UnfoldConv1d(4, 4, 3, groups=2), "ungrouped"),
     (lambda: UnfoldConv1d(4, 4, 3, dilation=2), "undilated"),
     (lambda: UnfoldConv1d(4, 4, 3, padding=1, padding_mode="reflect"), "zero-padded"),
     (lambda: UnfoldConv1d(4, 4, 3, padding="same"), "as a number"),
     (lambda: FoldConvTranspose1d(4, 4, 4, 2, 1, output_padding=1), "output padding")],
)  # fmt: skip
def test_unsupported_convolutions_are_refused(make, match) -> None:
    with pytest.raises(ValueError, match=match):
        make()


def test_unet_equals_the_unet_of_torch_convolutions() -> None:
    """The whole UNet, ours vs torch's convolutions: the same output, and each one's state
    dict loads strictly into the other (checkpoints of either kind load)."""
    ours = ConditionalUnet1D(4, 6, (8, 16, 32), groups=4)
    theirs = copy.deepcopy(ours)
    torch_convolutions(theirs)
    assert not any(isinstance(m, UnfoldConv1d | FoldConvTranspose1d) for m in theirs.modules())
    g = torch.Generator().manual_seed(3)
    x, cond = torch.randn(5, 4, 4, generator=g), torch.randn(5, 6, generator=g)
    k = torch.randint(0, 100, (5,), generator=g)
    torch.testing.assert_close(ours(x, k, cond), theirs(x, k, cond), rtol=1e-5, atol=1e-6)
    fresh = ConditionalUnet1D(4, 6, (8, 16, 32), groups=4)
    torch_convolutions(fresh)
    fresh.load_state_dict(ours.state_dict(), strict=True)
    ConditionalUnet1D(4, 6, (8, 16, 32), groups=4).load_state_dict(fresh.state_dict(), strict=True)
    torch.testing.assert_close(fresh(x, k, cond), ours(x, k, cond), rtol=1e-5, atol=1e-6)
