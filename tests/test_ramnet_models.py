"""RAM Net and baselines: parameter counts, shapes, state, gradients, registry, checkpoints."""

import pytest
import torch

import ramnet
from ramnet import DepthEncoding, build_model

# Measured on the released classes (rpg_ramnet's ``model/model.py`` and configs): base 32, 3 encoders.
PAPER_COUNTS = {"ramnet": 14_884_353, "e": 10_710_401, "i": 10_707_201, "ei": 10_711_201, "ei-ff": 4_516_257}
RAMNET_MODULES = {
    "head_image": 832,
    "head_events": 4_032,
    "encoders_image": 1_075_648,
    "encoders_events": 1_075_648,
    "state_combination_events": 4_646_208,
    "state_combination_image": 4_646_208,
    "decoder.resblocks": 2_360_320,
    "decoder.decoders": 1_075_424,
    "decoder.pred": 33,
}


def _count(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def _inputs(name: str, n: int, length: int, height: int, width: int, k: int = 5):
    g = torch.Generator().manual_seed(0)
    events = torch.randn(n, length, 1 if name == "ei-ff" else k, 5, height, width, generator=g)
    images = torch.rand(n, length, 1, height, width, generator=g)
    return events, images


@pytest.mark.parametrize("name", list(PAPER_COUNTS))
def test_parameter_count_equals_released_code(name):
    assert _count(build_model(name)) == PAPER_COUNTS[name]


def test_ramnet_parameter_count_per_module():
    model = build_model("ramnet")
    for path, expected in RAMNET_MODULES.items():
        assert _count(model.get_submodule(path)) == expected, path


def test_registry_names_and_errors():
    assert ramnet.list_models() == ["ramnet", "e", "i", "ei", "ei-ff"]
    with pytest.raises(ValueError, match="unknown model"):
        build_model("e2vid")
    with pytest.raises(TypeError, match="build_model"):
        build_model("ramnet", hidden_size=3)
    small = build_model("ramnet", base_channels=8, num_encoders=2)
    assert small.build_options == {"name": "ramnet", "base_channels": 8, "num_encoders": 2}
    assert [s.shape[1] for s in small.init_state(1, 16, 16)] == [16, 32]


def test_registry_name_of_a_built_model(tmp_path):
    from ramnet.registry import model_name

    assert [model_name(build_model(n, base_channels=4)) for n in ramnet.list_models()] == ramnet.list_models()
    with pytest.raises(ValueError, match="build_model"):
        model_name(ramnet.RecurrentUNet("ei", base_channels=4))
    with pytest.raises(ValueError, match="build_model"):
        ramnet.save_checkpoint(tmp_path / "ckpt.pt", ramnet.RAMNet(base_channels=4), depth_encoding=DepthEncoding())


@pytest.mark.parametrize("size", [(256, 512), (224, 224)])
def test_ramnet_full_size_shapes_and_range(size):
    h, w = size
    model = build_model("ramnet").eval()
    with torch.no_grad():
        state = model.update_events(torch.randn(1, 5, h, w), None)
        assert [tuple(s.shape) for s in state] == [(1, 64, h // 2, w // 2), (1, 128, h // 4, w // 4), (1, 256, h // 8, w // 8)]
        state = model.update_image(torch.rand(1, 1, h, w), state)
        depth = model.decode(state)
    assert depth.shape == (1, 1, h, w)
    assert torch.all((depth > 0) & (depth < 1))


@pytest.mark.parametrize("name", ["e", "i", "ei", "ei-ff"])
@pytest.mark.parametrize("size", [(256, 512), (224, 224)])
def test_baseline_full_size_shapes_and_range(name, size):
    h, w = size
    model = build_model(name).eval()
    events, images = _inputs(name, 1, 1, h, w, k=2)
    with torch.no_grad():
        pred, _ = model(events, images)
    steps = {"e": 2, "i": 1, "ei": 2, "ei-ff": 1}[name]
    assert pred.shape == (1, 1, steps, 1, h, w)
    assert torch.all((pred > 0) & (pred < 1))


@pytest.mark.parametrize("name", list(PAPER_COUNTS))
def test_forward_over_packages_small(name):
    model = build_model(name, base_channels=4)
    events, images = _inputs(name, 2, 3, 32, 48)
    pred, state = model(events, images)
    steps = {"ramnet": 6, "e": 5, "i": 1, "ei": 5, "ei-ff": 1}[name]
    assert pred.shape == (2, 3, steps, 1, 32, 48)
    # continuing from the returned state equals running everything at once
    with torch.no_grad():
        first, s1 = model(events[:, :2], images[:, :2])
        second, _ = model(events[:, 2:], images[:, 2:], s1)
    torch.testing.assert_close(torch.cat([first, second], 1), pred.detach())


def test_ramnet_state_carries_information():
    torch.manual_seed(0)
    model = build_model("ramnet", base_channels=8).eval()
    voxel = torch.randn(1, 5, 32, 32)
    image = torch.rand(1, 1, 32, 32)
    with torch.no_grad():
        events_only = model.decode(model.update_events(voxel, None))
        image_then_events = model.decode(model.update_events(voxel, model.update_image(image, None)))
        image_only = model.decode(model.update_image(image, model.init_state(1, 32, 32)))
        image_from_none = model.decode(model.update_image(image, None))
    assert not torch.allclose(events_only, image_then_events, atol=1e-6)
    torch.testing.assert_close(image_only, image_from_none)  # init_state is the zero (None) state


def test_ramnet_asynchronous_any_order_and_rate():
    model = build_model("ramnet", base_channels=4).eval()
    state = None
    with torch.no_grad():
        for kind in ["image", "image", "events", "events", "events", "image", "events"]:
            if kind == "image":
                state = model.update_image(torch.rand(2, 1, 16, 24), state)
            else:
                state = model.update_events(torch.randn(2, 5, 16, 24), state)
            assert model.decode(state).shape == (2, 1, 16, 24)


def test_ramnet_forward_matches_asynchronous_calls():
    model = build_model("ramnet", base_channels=4).eval()
    events, images = _inputs("ramnet", 1, 2, 16, 16)
    with torch.no_grad():
        pred, state = model(events, images)
        s = None
        for l in range(2):
            for k in range(5):
                s = model.update_events(events[:, l, k], s)
                torch.testing.assert_close(model.decode(s), pred[:, l, k])
            s = model.update_image(images[:, l], s)
            torch.testing.assert_close(model.decode(s), pred[:, l, 5])


def test_ei_stacks_last_seen_frame():
    model = build_model("ei", base_channels=4).eval()
    events, images = _inputs("ei", 1, 2, 16, 16, k=3)
    seen = []
    original = model.step

    def spy(x, state=None):
        seen.append(x[:, -1].clone())
        return original(x, state)

    model.step = spy
    with torch.no_grad():
        model(events, images)
    expected = [torch.zeros(1, 16, 16), torch.zeros(1, 16, 16), images[:, 0, 0], images[:, 0, 0], images[:, 0, 0], images[:, 1, 0]]
    for got, want in zip(seen, expected):
        torch.testing.assert_close(got, want)


def test_input_size_errors():
    model = build_model("ramnet", base_channels=4)
    with pytest.raises(ValueError, match="divisible by 8"):
        model.update_events(torch.randn(1, 5, 20, 16))
    with pytest.raises(ValueError, match=r"\(N, 1, H, W\)"):
        model.update_image(torch.rand(1, 3, 16, 16))


@pytest.mark.parametrize("name", ["ramnet", "e", "i", "ei"])
def test_gradients_reach_first_step_of_10_packages(name):
    torch.manual_seed(0)
    model = build_model(name, base_channels=4)
    events, images = _inputs(name, 1, 10, 16, 16)
    events.requires_grad_(True)
    images.requires_grad_(True)
    pred, _ = model(events, images)
    # supervise only the last package
    target = torch.rand(1, 1, 1, 16, 16)
    loss = ramnet.sequence_loss(pred[:, -1:], target, num_supervised_steps=model.num_supervised_steps)
    loss.backward()
    grad = images.grad[:, 0] if name == "i" else events.grad[:, 0, 0]
    assert grad.abs().sum() > 0
    first_conv = model.head_events.conv if name == "ramnet" else model.head.conv
    assert first_conv.weight.grad.abs().sum() > 0


def test_checkpoint_round_trip(tmp_path):
    model = build_model("ei", base_channels=4, num_encoders=2)
    encoding = DepthEncoding(max_depth_m=80.0, alpha=3.7)
    ramnet.save_checkpoint(tmp_path / "ckpt.pt", model, depth_encoding=encoding, extra={"epoch": 3})
    loaded, enc, extra = ramnet.load_checkpoint(tmp_path / "ckpt.pt")
    assert enc == encoding and extra == {"epoch": 3}
    assert loaded.build_options == model.build_options
    for a, b in zip(model.state_dict().values(), loaded.state_dict().values()):
        torch.testing.assert_close(a, b)
