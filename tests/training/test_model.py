"""The network on the tiny configuration: shapes, gradients, the inference path, and its parts."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from reference_impls.cost_volume import loop_cost_volume
from training.model import VARIANTS, ModelConfig, build_model
from training.model.aggregation import GranularConv3d
from training.model.cost_volume import CostVolume
from training.model.layers import linear_resize
from training.model.regression import SoftArgmin

TINY = ModelConfig.tiny()
BATCH, HEIGHT, WIDTH = 2, 32, 64
EDGE_VARIANTS = [name for name, spec in VARIANTS.items() if spec.edge_branch]


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _pair(seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    generator = torch.Generator().manual_seed(seed)
    return (torch.randn(BATCH, 3, HEIGHT, WIDTH, generator=generator),
            torch.randn(BATCH, 3, HEIGHT, WIDTH, generator=generator))


def _model(variant: str, **config: object) -> torch.nn.Module:
    torch.manual_seed(0)
    return build_model(variant, TINY.replace(**config) if config else TINY)


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_output_shapes_in_training_and_eval_mode(variant: str) -> None:
    model = _model(variant)
    left, right = _pair()
    out = model(left, right)
    assert [tuple(d.shape) for d in out["disp"]] == [(BATCH, HEIGHT, WIDTH)] * 3
    if VARIANTS[variant].edge_branch:
        assert tuple(out["edge_logits"].shape) == (BATCH, 1, HEIGHT, WIDTH)
    else:
        assert out["edge_logits"] is None
    model.eval()
    with torch.no_grad():
        out = model(left, right)
    assert [tuple(d.shape) for d in out["disp"]] == [(BATCH, HEIGHT, WIDTH)]
    assert out["edge_logits"] is None
    disp = out["disp"][0]
    assert disp.dtype == torch.float32
    assert bool(((disp >= 0) & (disp <= TINY.max_disp - 1)).all())   # an expectation over 0..D-1


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_gradients_reach_every_parameter_in_training(variant: str) -> None:
    model = _model(variant)
    out = model(*_pair())
    loss = sum(d.mean() for d in out["disp"])
    if out["edge_logits"] is not None:
        loss = loss + out["edge_logits"].mean()
    loss.backward()
    missing = [name for name, p in model.named_parameters() if p.grad is None or not bool(p.grad.abs().sum() > 0)]
    assert missing == []


@pytest.mark.parametrize("variant", EDGE_VARIANTS)
def test_inference_does_not_run_the_edge_head(variant: str) -> None:
    model = _model(variant).eval()
    calls = {"head": 0, "top": 0}
    model.edge_branch.head.register_forward_hook(lambda *_: calls.__setitem__("head", calls["head"] + 1))
    model.edge_branch.top.register_forward_hook(lambda *_: calls.__setitem__("top", calls["top"] + 1))
    with torch.no_grad():
        model(*_pair())
    # Dedge-SPP needs F5 of both views; with PSMNet's SPP nothing of the edge branch runs.
    assert calls == {"head": 0, "top": 2 if VARIANTS[variant].dedge_spp else 0}
    model.train()
    model(*_pair())
    assert calls["head"] == 1


def test_eval_output_is_the_training_mode_last_output_given_the_same_batch_statistics() -> None:
    # With BatchNorm frozen (eval), training and inference differ only in what is returned.
    model = _model("dedge-agmnet").eval()
    left, right = _pair()
    with torch.no_grad():
        last = model(left, right)["disp"][0]
        model.training = model.output.training = True   # the flags only: BatchNorm stays in eval
        all_three = model(left, right)["disp"]
    assert torch.allclose(all_three[-1], last, atol=1e-6)


def test_deterministic_option_gives_the_same_outputs() -> None:
    # Training mode: BatchNorm normalises with batch statistics, as it does when this matters.
    plain = _model("dedge-agmnet")
    deterministic = build_model("dedge-agmnet", TINY.replace(deterministic=True))
    deterministic.load_state_dict(plain.state_dict())
    left, right = _pair()
    with torch.no_grad():
        expected, got = plain(left, right), deterministic(left, right)
    for a, b in zip(expected["disp"], got["disp"]):
        assert torch.allclose(a, b, atol=1e-4)
    assert torch.allclose(expected["edge_logits"], got["edge_logits"], atol=1e-5)


def test_runs_under_cpu_autocast() -> None:
    model = _model("dedge-agmnet").eval()
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        disp = model(*_pair())["disp"][0]
    assert disp.shape == (BATCH, HEIGHT, WIDTH)
    assert bool(torch.isfinite(disp).all())


def test_bad_inputs_raise_clear_errors() -> None:
    model = _model("agmnet")
    assert model.size_multiple == 16
    left, right = _pair()
    with pytest.raises(ValueError, match="multiple of 16"):
        model(left[..., :40], right[..., :40])
    with pytest.raises(ValueError, match="differ in shape"):
        model(left, right[:1])
    with pytest.raises(ValueError, match="smaller than the largest SPP pool"):
        model(left[..., :16, :], right[..., :16, :])
    with pytest.raises(KeyError, match="psmnet, agmnet, agmnet-cv"):
        build_model("gcnet")


def test_config_validation_and_round_trip() -> None:
    with pytest.raises(ValueError, match="multiple of 16"):
        ModelConfig(max_disp=100)
    with pytest.raises(ValueError, match="divisible by granular_groups"):
        ModelConfig(granular_groups=3)
    assert ModelConfig.from_dict(TINY.to_dict()) == TINY
    with pytest.raises(ValueError, match="unknown ModelConfig fields"):
        ModelConfig.from_dict({"width": 3})


def test_cost_volume_holds_shifted_features_and_their_distance() -> None:
    left = torch.arange(1, 9, dtype=torch.float32).view(1, 2, 1, 4)     # channel 0: 1..4, channel 1: 5..8
    right = torch.full((1, 2, 1, 4), 10.0)
    right[0, :, 0, :] = torch.tensor([[10.0, 20.0, 30.0, 40.0], [1.0, 2.0, 3.0, 4.0]])
    volume = CostVolume(num_disparities=3, with_distance=True)(left, right)
    assert volume.shape == (1, 6, 3, 1, 4)
    d = 2   # columns x >= 2 pair left(x) with right(x - 2); columns 0, 1 stay zero
    assert volume[0, :2, d, 0].tolist() == [[0, 0, 3, 4], [0, 0, 7, 8]]
    assert volume[0, 2:4, d, 0].tolist() == [[0, 0, 10, 20], [0, 0, 1, 2]]
    assert volume[0, 4:, d, 0].tolist() == [[0, 0, 7, 16], [0, 0, 6, 6]]
    assert CostVolume(3, with_distance=False)(left, right).shape == (1, 4, 3, 1, 4)


@pytest.mark.parametrize("with_distance", [True, False])
@pytest.mark.parametrize("shape, disparities", [((2, 8, 5, 24), 6), ((1, 3, 2, 4), 7)])   # also D > w
def test_vectorised_cost_volume_equals_the_loop_with_and_without_gradients(
        shape: tuple[int, int, int, int], disparities: int, with_distance: bool) -> None:
    generator = torch.Generator().manual_seed(3)
    left, right = torch.randn(shape, generator=generator), torch.randn(shape, generator=generator)
    build = CostVolume(disparities, with_distance)
    expected = loop_cost_volume(left, right, disparities, with_distance)
    with torch.no_grad():
        assert torch.equal(build(left, right), expected)                    # the preallocated fill
    grad_out = torch.randn(expected.shape, generator=generator)
    grads = []
    for make in (build, lambda a, b: loop_cost_volume(a, b, disparities, with_distance)):
        a, b = left.clone().requires_grad_(), right.clone().requires_grad_()
        volume = make(a, b)
        if make is build:
            assert torch.equal(volume.detach(), expected)                    # the differentiable stack
        (volume * grad_out).sum().backward()
        grads.append((a.grad, b.grad))
    for ours, reference in zip(*grads):
        torch.testing.assert_close(ours, reference, rtol=1e-6, atol=1e-5)   # summed in another order


def test_soft_argmin_is_the_expectation_under_softmax_of_minus_cost() -> None:
    regress = SoftArgmin(max_disp=5)
    cost = torch.zeros(1, 5, 1, 2)
    cost[0, 3, 0, 0] = -100.0          # lowest cost at disparity 3
    disp = regress(cost)
    assert disp[0, 0, 0].item() == pytest.approx(3.0, abs=1e-6)
    assert disp[0, 0, 1].item() == pytest.approx(2.0, abs=1e-6)   # uniform: mean of 0..4
    cost = torch.tensor([0.0, float(torch.log(torch.tensor(3.0)))]).view(1, 2, 1, 1)   # p = (3/4, 1/4)
    assert SoftArgmin(2)(cost).item() == pytest.approx(0.25, abs=1e-6)


@pytest.mark.parametrize("size", [(8, 4, 4), (7, 13, 5)])
def test_deterministic_resize_matches_trilinear_interpolation(size: tuple[int, int, int]) -> None:
    x = torch.randn(2, 3, 2, 4, 3, generator=torch.Generator().manual_seed(1))
    expected = F.interpolate(x, size=size, mode="trilinear", align_corners=False)
    assert torch.allclose(linear_resize(x, size, deterministic=True), expected, atol=1e-6)
    image = x[:, :, 0]
    expected_2d = F.interpolate(image, size=size[1:], mode="bilinear", align_corners=False)
    assert torch.allclose(linear_resize(image, size[1:], deterministic=True), expected_2d, atol=1e-6)


def _granular_groups_out(conv: GranularConv3d, x: torch.Tensor) -> list[torch.Tensor]:
    """The G group outputs y_1..y_G (the point-wise conv's input, split back into groups)."""
    captured: list[torch.Tensor] = []
    handle = conv.point_wise.register_forward_pre_hook(lambda _m, inputs: captured.append(inputs[0].clone()))
    with torch.no_grad():
        conv(x)
    handle.remove()
    return list(torch.chunk(captured[0], conv.groups, dim=1))


@pytest.mark.parametrize("form, convolved", [("eq5", 3), ("all-groups", 4)])
def test_granular_conv_cost(form: str, convolved: int) -> None:
    channels, groups = 16, 4
    width = channels // groups
    conv = GranularConv3d(channels, channels, groups, form=form)
    # convolved groups of width^2 * 27 and their BN (2 per channel), point-wise C^2 and its BN
    expected = convolved * (27 * width * width + 2 * width) + channels * channels + 2 * channels
    assert sum(p.numel() for p in conv.parameters()) == expected == {3: 1608, 4: 2048}[convolved]
    assert len(conv.group_convs) == convolved
    assert conv.hierarchical and not GranularConv3d(16, 32, groups, stride=2).hierarchical
    with pytest.raises(ValueError, match="granular form must be one of"):
        GranularConv3d(channels, channels, groups, form="res2net")
    with pytest.raises(ValueError, match="granular_form must be one of"):
        ModelConfig(granular_form="res2net")


# Which group outputs y_1..y_4 change when one input group x_g is bumped: eq. 5 passes x_1 through
# and starts the chain at y_2 = K_2(x_2); the all-groups form chains from y_1 = K_1(x_1).
HIERARCHY = {
    "eq5": {0: [True, False, False, False], 1: [False, True, True, True], 3: [False, False, False, True]},
    "all-groups": {0: [True, True, True, True], 1: [False, True, True, True], 3: [False, False, False, True]},
}


@pytest.mark.parametrize("form", list(HIERARCHY))
def test_granular_conv_hierarchy(form: str) -> None:
    channels, groups = 16, 4
    width = channels // groups
    torch.manual_seed(0)
    conv = GranularConv3d(channels, channels, groups, form=form).eval()
    x = torch.randn(1, channels, 3, 4, 4, generator=torch.Generator().manual_seed(2))
    base = _granular_groups_out(conv, x)
    if form == "eq5":
        assert torch.equal(base[0], x[:, :width])          # y_1 = x_1, untouched
    for group, expect_changed in HIERARCHY[form].items():
        bumped = x.clone()
        bumped[:, group * width : (group + 1) * width] += 1.0
        outputs = _granular_groups_out(conv, bumped)
        assert [not torch.equal(a, b) for a, b in zip(base, outputs)] == expect_changed, group
