"""DP's UNet convolutions: the im2col forms equal torch's convolutions."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from lcgym_algos.dp import ConditionalUnet1D, FoldConvTranspose1d, UnfoldConv1d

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


@pytest.mark.parametrize(("channels", "length"), [(32, 1), (64, 2), (5, 3)])
def test_fold_conv_transpose_equals_conv_transpose1d(channels, length) -> None:
    torch.manual_seed(0)
    ours = FoldConvTranspose1d(channels, channels, 4, 2, 1)  # the UNet's upsampler
    x = torch.randn(3, channels, length, generator=torch.Generator().manual_seed(2))
    _pair(ours, nn.ConvTranspose1d(channels, channels, 4, 2, 1), x)


def test_unsupported_convolutions_are_refused() -> None:
    with pytest.raises(ValueError, match="ungrouped"):
        UnfoldConv1d(4, 4, 3, groups=2)
    with pytest.raises(ValueError, match="output padding"):
        FoldConvTranspose1d(4, 4, 4, 2, 1, output_padding=1)


def test_unet_state_dict_is_torch_convolutions() -> None:
    """Checkpoints written with torch's convolutions load (same keys and shapes)."""
    net = ConditionalUnet1D(4, 6, (8, 16), groups=4)
    convs = [m for m in net.modules() if isinstance(m, nn.Conv1d | nn.ConvTranspose1d)]
    assert convs and all(isinstance(m, UnfoldConv1d | FoldConvTranspose1d) for m in convs)
    for module in convs:
        plain = type(module).__mro__[1]
        twin = plain(module.in_channels, module.out_channels, module.kernel_size,
                     module.stride, module.padding)  # fmt: skip
        assert {k: v.shape for k, v in twin.state_dict().items()} == {
            k: v.shape for k, v in module.state_dict().items()
        }
