"""The ball detector: target encoding and decoding, the AP metric, a tiny training run."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dexdribbler.perception.detector import STRIDE, BallNet, average_precision, decode, encode, infer, iou, loss


def _perfect_output(boxes: list[np.ndarray | None], height: int, width: int) -> torch.Tensor:
    """Head outputs that encode ``boxes`` exactly (what a perfect network would emit)."""
    target = encode(boxes, height, width)
    out = torch.full((len(boxes), 5, height // STRIDE, width // STRIDE), -10.0)
    for i, box in enumerate(boxes):
        if box is None:
            continue
        cell = int(target["cell"][i])
        iy, ix = divmod(cell, width // STRIDE)
        ox, oy, lw, lh = target["reg"][i].tolist()
        out[i, 0, iy, ix] = 10.0
        out[i, 1:3, iy, ix] = torch.logit(torch.tensor([ox, oy]).clamp(1e-4, 1 - 1e-4))
        out[i, 3:5, iy, ix] = torch.tensor([lw, lh])
    return out


def test_encode_then_decode_gives_the_box_back() -> None:
    boxes = [np.array([100.0, 60.0, 130.0, 92.0]), None, np.array([3.0, 5.0, 11.0, 12.0])]
    found = decode(_perfect_output(boxes, 200, 232), k=1)
    for box, dets in zip(boxes, found, strict=True):
        if box is None:
            assert dets[0][1] < 1e-3  # nothing scores in an image without a ball
        else:
            np.testing.assert_allclose(dets[0][0], box, atol=1e-2)
            assert dets[0][1] > 0.99


def test_iou_and_average_precision_on_hand_cases() -> None:
    a = np.array([0.0, 0.0, 10.0, 10.0])
    assert iou(a, a) == pytest.approx(1.0)
    assert iou(a, np.array([5.0, 0.0, 15.0, 10.0])) == pytest.approx(50 / 150)
    truths = [a, a, None]
    perfect = [[(a, 0.9)], [(a, 0.8)], []]
    assert average_precision(perfect, truths) == pytest.approx(1.0)
    # a confident false positive ranked first: precisions 0, 1/2, 2/3 at recalls 0, 0.5, 1;
    # the envelope (max precision at any higher recall) makes both recall steps 2/3
    with_fp = [[(a, 0.9)], [(a, 0.8)], [(a, 0.95)]]
    assert average_precision(with_fp, truths) == pytest.approx(2 / 3)
    missed = [[(a, 0.9)], [(a + 20, 0.8)], []]  # second box misses: recall stops at 0.5
    assert average_precision(missed, truths) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="at least one true box"):
        average_precision([[]], [None])


def test_a_few_steps_fit_a_synthetic_ball() -> None:
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    height, width = 64, 80
    images, boxes = [], []
    for _ in range(8):  # a bright disc on a dark, noisy floor
        image = rng.integers(0, 60, size=(height, width, 3)).astype(np.float32)
        cx, cy, r = rng.uniform(15, 65), rng.uniform(15, 50), rng.uniform(5, 9)
        yy, xx = np.mgrid[0:height, 0:width]
        image[(xx - cx) ** 2 + (yy - cy) ** 2 <= r**2] = 230
        images.append(image)
        boxes.append(np.array([cx - r, cy - r, cx + r, cy + r]))
    x = torch.from_numpy(np.stack(images)).permute(0, 3, 1, 2) / 255.0
    target = encode(boxes, height, width)
    net = BallNet(width=8)
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    first = None
    for _ in range(60):
        losses = loss(net(x), target)
        first = first if first is not None else float(losses["total"])
        opt.zero_grad()
        losses["total"].backward()
        opt.step()
    assert float(losses["total"]) < 0.5 * first
    net.eval()
    assert average_precision(decode(net(x), k=3), boxes, 0.5) > 0.5


def test_flip_test_is_mirror_consistent_and_keeps_a_symmetric_box() -> None:
    torch.manual_seed(0)
    net = BallNet(width=8).eval()
    images = torch.rand(2, 3, 64, 96)
    with torch.no_grad():
        a, b = infer(net, images, flip=True), infer(net, images.flip(-1), flip=True)
        plain = infer(net, images)
    torch.testing.assert_close(torch.sigmoid(a[:, 0]), torch.sigmoid(b[:, 0]).flip(-1), atol=1e-5, rtol=0)
    torch.testing.assert_close(torch.sigmoid(a[:, 1]), 1.0 - torch.sigmoid(b[:, 1]).flip(-1), atol=1e-5, rtol=0)
    torch.testing.assert_close(a[:, 3:5], b[:, 3:5].flip(-1), atol=1e-5, rtol=0)
    assert not torch.allclose(a, plain)
    # a network that finds the ball exactly in the image and in its mirror: the same box back
    box = np.array([31.0, 20.0, 51.0, 36.0])  # centre x 41: inside a cell, as is its mirror (55)
    mirror_box = np.array([96 - box[2], box[1], 96 - box[0], box[3]])
    image = torch.zeros(1, 3, 64, 96)
    image[..., 0] = 1.0  # marks the unmirrored image

    def exact(x: torch.Tensor) -> torch.Tensor:
        return _perfect_output([box if x[0, 0, 0, 0] == 1.0 else mirror_box], 64, 96)

    found, score = decode(infer(exact, image, flip=True), k=1)[0][0]  # type: ignore[arg-type]
    np.testing.assert_allclose(found, box, atol=1e-2)
    assert score > 0.99


class _Payload:
    marker = ""

    def __reduce__(self):  # runs at unpickling
        from pathlib import Path

        return (Path.touch, (Path(_Payload.marker),))


def test_a_detector_file_with_a_pickle_payload_is_refused_without_running_it(tmp_path) -> None:
    import pickle

    import pytest
    import torch

    from dexdribbler.perception.detector import FORMAT, BallDetector

    _Payload.marker = str(tmp_path / "ran")
    torch.save({"format": FORMAT, "payload": _Payload()}, tmp_path / "evil.pt", pickle_protocol=pickle.HIGHEST_PROTOCOL)
    with pytest.raises(ValueError, match="not a dexdribbler detector checkpoint"):
        BallDetector.load(str(tmp_path / "evil.pt"))
    assert not (tmp_path / "ran").exists()


@pytest.mark.parametrize("flip", [True, False])
def test_both_engines_find_the_same_boxes_and_a_bad_engine_is_refused(flip: bool) -> None:
    from dexdribbler.perception.detector import BallDetector

    torch.manual_seed(0)
    net = BallNet(width=8).eval()
    for m in net.modules():  # running statistics away from (0, 1), so that the graph's folded BN is checked
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.2, 0.2)
            m.running_var.uniform_(0.5, 2.0)
    images = np.random.default_rng(0).integers(0, 255, size=(3, 64, 96, 3), dtype=np.uint8)
    torch_det = BallDetector(net, (96, 64), min_score=0.0, flip_test=flip)
    ort_det = BallDetector(net, (96, 64), min_score=0.0, flip_test=flip, engine="onnxruntime")
    with torch.inference_mode():
        expected = torch_det.head(images)
    torch.testing.assert_close(ort_det.head(images), expected, atol=1e-4, rtol=1e-4)
    for a, b in zip(torch_det.detect(images), ort_det.detect(images), strict=True):
        np.testing.assert_allclose(a[0], b[0], atol=1e-3)
        assert abs(a[1] - b[1]) < 1e-4
    assert ort_det._session is not None  # the graph ran, not the module
    assert ort_det.head(images[:1]).shape == expected[:1].shape  # the graph takes any batch size
    with pytest.raises(ValueError, match="engine 'tensorrt' is not one of torch, onnxruntime"):
        BallDetector(net, (96, 64), engine="tensorrt")  # type: ignore[arg-type]
