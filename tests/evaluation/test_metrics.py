"""Metrics on hand-made masks with values worked out by hand."""

import math

import pytest
import torch

from ropedyn.evaluation.metrics import (
    EMPTY_CHAMFER_PENALTY,
    chamfer_px,
    empty_masks,
    iou,
    pixel_bce,
    pixel_mse,
    pixel_sse,
    squared_distance_to_mask,
    summarise,
)


def blank() -> torch.Tensor:
    return torch.zeros(50, 50)


def vertical_line(cols: range, rows: range = range(5, 45)) -> torch.Tensor:
    m = blank()
    m[rows.start : rows.stop, cols.start : cols.stop] = 1.0
    return m


def brute_chamfer(a: torch.Tensor, b: torch.Tensor) -> float:
    pa = torch.nonzero(a > 0.5).float()
    pb = torch.nonzero(b > 0.5).float()
    d = torch.cdist(pa, pb)
    return 0.5 * float(d.min(dim=1).values.mean() + d.min(dim=0).values.mean())


def test_identical_masks():
    m = vertical_line(range(10, 12))
    assert float(iou(m, m)) == 1.0
    assert float(chamfer_px(m, m)) == 0.0
    assert float(pixel_mse(m, m)) == 0.0
    assert float(pixel_sse(m, m)) == 0.0


def test_disjoint_single_pixels():
    a, b = blank(), blank()
    a[0, 0] = 1.0
    b[4, 3] = 1.0  # offset (3, 4): distance 5 both ways
    assert float(iou(a, b)) == 0.0
    assert float(chamfer_px(a, b)) == pytest.approx(5.0)
    assert float(pixel_sse(a, b)) == 2.0
    assert float(pixel_mse(a, b)) == pytest.approx(2.0 / 2500)


def test_asymmetric_chamfer_is_average_of_directed_means():
    a, b = blank(), blank()
    a[0, 0] = a[0, 1] = 1.0
    b[0, 3] = 1.0
    # a -> b: distances 3 and 2, mean 2.5; b -> a: 2. Average 2.25.
    assert float(chamfer_px(a, b)) == pytest.approx(2.25)
    assert float(chamfer_px(b, a)) == pytest.approx(2.25)


def test_shift_by_one_column():
    thin, thin_shifted = vertical_line(range(10, 11)), vertical_line(range(11, 12))
    assert float(chamfer_px(thin, thin_shifted)) == 1.0
    assert float(iou(thin, thin_shifted)) == 0.0
    wide, wide_shifted = vertical_line(range(10, 12)), vertical_line(range(11, 13))
    # 40 rows: intersection one column (40 px), union three columns (120 px).
    assert float(iou(wide, wide_shifted)) == pytest.approx(1 / 3)
    # Half the pixels of each side are 1 px away, half are shared.
    assert float(chamfer_px(wide, wide_shifted)) == pytest.approx(0.5)


def test_empty_masks():
    e, m = blank(), vertical_line(range(3, 4))
    assert float(iou(e, e)) == 1.0
    assert float(iou(e, m)) == 0.0
    assert float(chamfer_px(e, e)) == 0.0
    assert float(chamfer_px(e, m)) == pytest.approx(50 * math.sqrt(2))
    assert float(chamfer_px(m, e)) == pytest.approx(EMPTY_CHAMFER_PENALTY)
    assert torch.isinf(squared_distance_to_mask(torch.zeros(1, 50, 50, dtype=torch.bool))).all()


def test_batch_matches_per_sample_and_brute_force():
    g = torch.Generator().manual_seed(0)
    rand_a = (torch.rand(3, 50, 50, generator=g) > 0.93).float()
    rand_b = (torch.rand(3, 50, 50, generator=g) > 0.93).float()
    preds = torch.stack([blank(), vertical_line(range(10, 11)), blank(), *rand_a])
    targets = torch.stack(
        [blank(), vertical_line(range(11, 12)), vertical_line(range(2, 3)), *rand_b]
    )
    # Soft predictions: binarisation at 0.5 must give the same masks.
    soft = preds * 0.8 + 0.1
    batched = {f: f(soft, targets) for f in (pixel_mse, pixel_bce, iou, chamfer_px)}
    for f, values in batched.items():
        assert values.shape == (6,)
        singles = torch.stack([f(soft[i], targets[i])[0] for i in range(6)])
        torch.testing.assert_close(values, singles)
    for i in range(3, 6):
        assert float(batched[chamfer_px][i]) == pytest.approx(
            brute_chamfer(preds[i], targets[i]), rel=1e-5
        )
    # B x 1 x 50 x 50 is accepted too.
    torch.testing.assert_close(iou(soft[:, None], targets[:, None]), batched[iou])


def test_distance_transform_is_exact_at_every_pixel_or_at_the_pixels_asked():
    """Against brute force (every pixel to every True pixel) on masks of many densities, one
    empty; `at` gives the same values at its pixels and 0 elsewhere, per mask or shared, few
    pixels or most."""
    g = torch.Generator().manual_seed(1)
    masks = torch.rand(12, 50, 50, generator=g) < torch.rand(12, 1, 1, generator=g) * 0.3
    masks[0] = False
    masks[1] = False
    masks[1, 0, 49] = True  # one pixel in a corner: the farthest distances there are
    grid = torch.cartesian_prod(torch.arange(50.0), torch.arange(50.0))  # 2500 x 2
    full = squared_distance_to_mask(masks)
    assert torch.isinf(full[0]).all()
    for i in range(1, 12):
        brute = torch.cdist(grid, masks[i].nonzero().float()).pow(2).amin(dim=1).reshape(50, 50)
        torch.testing.assert_close(full[i], brute.round(), rtol=0, atol=0)
    at = torch.rand(12, 50, 50, generator=g) < 0.1
    dense = torch.rand(12, 50, 50, generator=g) < 0.6  # where every pixel's pass is cheaper
    for asked in (at, at[3], dense):  # per mask, the same pixels for every mask, most pixels
        part = squared_distance_to_mask(masks, at=asked)
        expected = torch.where(asked.expand_as(masks), full, torch.zeros_like(full))
        expected[0] = float("inf")  # an empty mask is inf everywhere, as without `at`
        torch.testing.assert_close(part, expected, rtol=0, atol=0)
    with pytest.raises(ValueError, match="at has shape"):
        squared_distance_to_mask(masks, at=at[:2])


def test_bce_finite_at_hard_predictions():
    t = vertical_line(range(20, 22))
    wrong = 1.0 - t
    worst = pixel_bce(wrong, t)
    assert torch.isfinite(worst).all()
    assert float(worst) == pytest.approx(-math.log(1e-6), rel=1e-3)
    assert float(pixel_bce(t, t)) < 1e-5


def test_shape_errors_name_the_argument():
    with pytest.raises(ValueError, match="pred"):
        iou(torch.zeros(2, 40, 40), torch.zeros(2, 50, 50))
    with pytest.raises(ValueError, match="differ"):
        iou(torch.zeros(2, 50, 50), torch.zeros(3, 50, 50))


def test_summarise():
    s = summarise(torch.tensor([1.0, 2.0, 3.0]))
    assert s["mean"] == pytest.approx(2.0)
    assert s["std"] == pytest.approx(math.sqrt(2 / 3))
    assert summarise(torch.tensor([4.0])) == {"mean": 4.0, "std": 0.0}
    with pytest.raises(ValueError):
        summarise(torch.tensor([]))


def test_empty_masks_counts_masks_with_no_pixel_above_half():
    half = torch.full((50, 50), 0.5)  # 0.5 is not above the threshold
    one_pixel = blank()
    one_pixel[7, 9] = 0.51
    preds = torch.stack([blank(), half, one_pixel, vertical_line(range(3, 5)), blank()])
    assert empty_masks(preds).tolist() == [True, True, False, False, True]
    assert empty_masks(preds[:, None]).tolist() == [True, True, False, False, True]
    assert empty_masks(one_pixel).tolist() == [False]
    assert empty_masks(one_pixel, threshold=0.6).tolist() == [True]
    # an empty prediction is what scores the Chamfer penalty against a rope
    assert float(chamfer_px(half, vertical_line(range(3, 5)))) == pytest.approx(
        EMPTY_CHAMFER_PENALTY
    )
