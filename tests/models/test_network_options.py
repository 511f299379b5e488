"""The autoencoder's options: coordinate planes, the decoder's refining convs and where it
starts, and older configs without them."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch

from ropedyn.config import WarpConfig, get_preset
from ropedyn.models import MODEL_NAMES

from .conftest import TINY, random_masks, seeded

# the models whose action networks take the action's numbers as input (theta_as_trig applies);
# the centreline model turns theta into a direction on the table itself (tests/models/
# test_centreline.py checks its continuity across theta = 0)
ACTION_INPUT_MODELS = [name for name in MODEL_NAMES if name != "centreline"]

TWO_PI = 2 * math.pi
TRIG = replace(TINY, theta_as_trig=True)


def test_coordinate_planes_give_each_pixel_its_column_and_row() -> None:
    from ropedyn.models.networks import CoordinatePlanes

    x = random_masks(2)
    out = CoordinatePlanes()(x)
    assert out.shape == (2, 3, 50, 50) and torch.equal(out[:, :1], x)
    ramp = torch.linspace(-1.0, 1.0, 50)
    assert torch.equal(out[1, 1, 7], ramp) and torch.equal(out[1, 2, :, 7], ramp)  # x; y


def test_encoder_coords_and_decoder_refine_change_only_what_they_name() -> None:
    base = replace(TINY, latent_activation="none")
    plain = seeded("lld", base)
    coords = seeded("lld", replace(base, encoder_coords=True))
    refine = seeded("lld", replace(base, decoder_refine=4))
    # the coordinate planes are no parameters: the same state keys, a wider first conv
    assert plain.state_dict().keys() == coords.state_dict().keys()
    assert coords.state_encoder.convs[0].weight.shape[1] == 3
    assert plain.state_encoder.convs[0].weight.shape[1] == 1
    # refine: the last transposed conv draws 4 channels, one 3x3 conv draws the logits
    last = refine.state_decoder.tconvs[-1]
    assert isinstance(last, torch.nn.Conv2d) and last.in_channels == 4 and last.out_channels == 1
    x = random_masks(3)
    for model in (plain, coords, refine):
        assert model.decode_logits(model.encode(x)).shape == (3, 1, 50, 50)
    # with the coordinates, a feature's value can carry the rope's column: the same lone pixel
    # one column over then encodes differently
    a, b = torch.zeros(1, 1, 50, 50), torch.zeros(1, 1, 50, 50)
    a[..., 20, 20], b[..., 20, 21] = 1.0, 1.0
    with torch.no_grad():
        coords.state_encoder.convs[0].weight.zero_()
        coords.state_encoder.convs[0].weight[:, 1, 1, 1] = 1.0  # each conv reads x's column
        coords.state_encoder.convs[0].bias.fill_(-1.0)  # so off the rope nothing passes
        coords.state_encoder.convs[0].weight[:, 0, 1, 1] = 2.0
        ga, gb = coords.encode(a), coords.encode(b)
    assert not torch.allclose(ga, gb)


def test_old_model_configs_read_without_the_new_fields() -> None:
    from dataclasses import asdict

    from ropedyn.config import RunConfig

    d = asdict(get_preset("default"))
    for name in ("encoder_coords", "decoder_refine", "decoder_start", "lld_warp", "pos_weight"):
        del d["model_config"][name]
    old = RunConfig.from_dict(d)
    assert old.model_config.pos_weight == 1.0  # the plain sum, as every earlier run trained
    # a section missing from an old config takes the values its runs were trained with: the
    # dataclass defaults, not the preset's later choices (the preset's lld_warp changed since)
    preset = get_preset("default")
    assert old == replace(preset, model_config=replace(preset.model_config, lld_warp=WarpConfig()))
    assert old.model_config.decoder_start == 3
    assert old.model_config.lld_warp.smooth_weight == 3000.0
    from ropedyn.config import preset_for

    warp_preset = preset_for("default", "lld-warp")  # the family's settings on the default
    warp = asdict(warp_preset)
    later = ("detach_context", "flow_weight", "unet_channels", "crop", "crop_channels")
    for name in later:  # added to lld_warp later
        del warp["model_config"]["lld_warp"][name]
    read = RunConfig.from_dict(warp).model_config.lld_warp
    assert not read.detach_context and read.flow_weight == 0.0 and read.unet_channels == 0
    assert read.crop == 0  # no patch: the field those runs were trained with
    assert warp_preset.model_config.lld_warp.detach_context
    assert warp_preset.model_config.lld_warp.flow_weight
    with pytest.raises(ValueError, match="decoder_refine"):
        replace(TINY, decoder_refine=-1)
    with pytest.raises(ValueError, match="encoder_coords"):
        replace(TINY, encoder_coords="yes")
    for bad in (7, True, 3.0):
        with pytest.raises(ValueError, match="decoder_start"):
            replace(TINY, decoder_start=bad)


@pytest.mark.parametrize("start", [3, 5, 9, 15, 27])
def test_decoder_start_writes_its_map_and_runs_the_convs_after_it(start: int) -> None:
    from ropedyn.config import DECODER_STARTS

    cfg = replace(TINY, latent_activation="none", decoder_start=start)
    model = seeded("lld", cfg)
    first = DECODER_STARTS.index(start)
    decoder = model.state_decoder
    assert decoder.fc.out_features == cfg.decoder_channels[first] * start * start
    tconvs = [m for m in decoder.tconvs if isinstance(m, torch.nn.ConvTranspose2d)]
    assert len(tconvs) == 5 - first
    assert tconvs[0].in_channels == cfg.decoder_channels[first] and tconvs[-1].out_channels == 1
    x = random_masks(2)
    logits = model.decode_logits(model.encode(x))
    assert logits.shape == (2, 1, 50, 50)
    logits.sum().backward()  # every decoder weight takes part
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in decoder.parameters())


def test_decoder_start_lays_the_map_out_in_space() -> None:
    """One active cell of the FC's 15 x 15 map changes the mask only near that cell's place."""
    model = seeded("lld", replace(TINY, latent_activation="none", decoder_start=15))
    decoder = model.state_decoder
    c0 = decoder.c0
    with torch.no_grad():
        decoder.fc.weight.zero_()
        decoder.fc.bias.zero_()
        base = decoder(torch.zeros(1, TINY.latent_state))
        cell = torch.zeros(c0, 15, 15)
        cell[:, 2, 12] = 1.0  # row 2, column 12 of 15: the upper right
        decoder.fc.bias.copy_(cell.flatten())
        changed = (decoder(torch.zeros(1, TINY.latent_state)) - base).abs()[0, 0] > 1e-6
    rows, cols = torch.nonzero(changed, as_tuple=True)
    assert len(rows) > 0
    assert rows.max() < 20 and cols.min() > 30  # 2/15 and 12/15 of 50 px, plus the convs' reach
