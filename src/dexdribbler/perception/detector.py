"""A small dedicated ball detector for the fisheye images (paper Sec. "Deployment Phase").

The paper used YOLOv8 (ultralytics: AGPL-3.0, needs torchvision). This project ships a
single-class, CenterNet-style fully convolutional network in plain PyTorch instead (no extra
dependency, a permissive licence, about 0.3 M parameters; docs/perception.md gives the
measured accuracy and CPU time and the reasons). The dataset's YOLO labels stay usable for
users who prefer to train YOLO themselves.

Network: nine 3x3 conv-BN-ReLU layers down to stride 32 (the context a ball close to the lens
needs: it can span 150 px), two top-down upsampling steps fused with the stride-16 and
stride-8 features, and a 1x1 head at stride 8 with five channels per cell: ball-centre
heatmap logit, sub-cell centre offset (2) and log box size in px (2).
Training targets (``encode``): a Gaussian heatmap around the box centre (sigma from the box
size, at least one cell), offset and size at the centre cell. Loss: the CenterNet focal loss
on the heatmap plus L1 on offset and log-size at the centre cell.
Decoding (``decode``): 3x3 max-pool peak picking, the top ``k`` peaks as scored boxes.

Inference engines (``BallDetector(engine=...)``): ``torch`` runs the module; ``onnxruntime``
runs its ONNX graph (:func:`onnx_graph`, the flip test inside), built from the network when
the detector is made, on ``threads`` cores: the deployment runtime's choice, 1.5x faster than
torch for one frame and 1.3x for both cameras' frames in one call, on one thread of a 2-core
CPU (``dexdribbler bench deploy``, docs/deployment.md). Both give the same head outputs to 1e-4
(``tests/perception/test_detector.py``).
"""

from __future__ import annotations

import io
import math
from typing import Literal, get_args

import numpy as np
import torch
from torch import nn

STRIDE = 8
FORMAT = "dexdribbler-detector-1"


def _block(c_in: int, c_out: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False), nn.BatchNorm2d(c_out), nn.ReLU(inplace=True))


class BallNet(nn.Module):
    """(B, 3, H, W) float images in [0, 1] -> (B, 5, H / 8, W / 8) raw head outputs."""

    def __init__(self, width: int = 24) -> None:
        super().__init__()
        w = self.width = width
        self.stem = nn.Sequential(_block(3, 16, 2), _block(16, w, 2), _block(w, w))  # stride 4
        self.mid = nn.Sequential(_block(w, 2 * w, 2), _block(2 * w, 2 * w))  # stride 8
        self.deep = nn.Sequential(_block(2 * w, 64, 2), _block(64, 64))  # stride 16
        self.deeper = nn.Sequential(_block(64, 96, 2), _block(96, 96))  # stride 32: context for near balls
        self.lateral32 = nn.Conv2d(96, 64, 1)
        self.lateral = nn.Conv2d(64, 2 * w, 1)
        self.fuse = _block(2 * w, 2 * w)
        self.head = nn.Conv2d(2 * w, 5, 1)
        nn.init.constant_(self.head.bias, 0.0)
        with torch.no_grad():
            self.head.bias[0] = -4.0  # a rare positive class: start with a low heatmap

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        mid = self.mid(self.stem(images))
        deep = self.deep(mid)
        deep = deep + nn.functional.interpolate(self.lateral32(self.deeper(deep)), size=deep.shape[-2:])
        up = nn.functional.interpolate(self.lateral(deep), size=mid.shape[-2:], mode="nearest")
        return self.head(self.fuse(mid + up))


def encode(boxes: list[np.ndarray | None], height: int, width: int) -> dict[str, torch.Tensor]:
    """Training targets of a batch: at most one box (x0, y0, x1, y1) px per image."""
    gh, gw = height // STRIDE, width // STRIDE
    n = len(boxes)
    heat = torch.zeros(n, gh, gw)
    reg = torch.zeros(n, 4)
    cell = torch.zeros(n, dtype=torch.long)
    has = torch.zeros(n, dtype=torch.bool)
    ys, xs = torch.meshgrid(torch.arange(gh).float(), torch.arange(gw).float(), indexing="ij")
    for i, box in enumerate(boxes):
        if box is None:
            continue
        x0, y0, x1, y1 = (float(v) for v in box)
        cx, cy = (x0 + x1) / 2 / STRIDE, (y0 + y1) / 2 / STRIDE
        ix, iy = min(int(cx), gw - 1), min(int(cy), gh - 1)
        sigma = max(1.0, (x1 - x0 + y1 - y0) / 2 / STRIDE / 3)
        heat[i] = torch.exp(-((xs - ix) ** 2 + (ys - iy) ** 2) / (2 * sigma**2))
        heat[i, iy, ix] = 1.0
        reg[i] = torch.tensor([cx - ix, cy - iy, math.log(max(x1 - x0, 1.0)), math.log(max(y1 - y0, 1.0))])
        cell[i] = iy * gw + ix
        has[i] = True
    return {"heat": heat, "reg": reg, "cell": cell, "has": has}


def loss(output: torch.Tensor, target: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """CenterNet focal loss (alpha 2, beta 4) + L1 on offset and log-size at the centre cell."""
    logit = output[:, 0]
    prob = torch.sigmoid(logit).clamp(1e-4, 1 - 1e-4)
    heat = target["heat"]
    pos = heat.eq(1.0).float()
    pos_loss = -(torch.log(prob) * (1 - prob) ** 2 * pos).sum()
    neg_loss = -(torch.log(1 - prob) * prob**2 * (1 - heat) ** 4 * (1 - pos)).sum()
    num_pos = pos.sum().clamp_min(1.0)
    heat_loss = (pos_loss + neg_loss) / num_pos
    has = target["has"]
    if has.any():
        flat = output[has, 1:].flatten(2)  # (P, 4, cells)
        pred = flat.gather(2, target["cell"][has][:, None, None].expand(-1, 4, 1))[..., 0]
        pred = torch.cat([torch.sigmoid(pred[:, :2]), pred[:, 2:]], dim=1)
        reg_loss = (pred - target["reg"][has]).abs().mean()
    else:
        reg_loss = output.sum() * 0.0
    return {"total": heat_loss + reg_loss, "heatmap": heat_loss, "box": reg_loss}


FLIP_TEST = True
"""Default inference mode: test-time flip (measured in docs/perception.md: +0.03 AP@0.5 on the
unseen test set for twice the compute)."""


class FlipTest(nn.Module):
    """:func:`infer` with ``flip=True`` as one module (for the ONNX export)."""

    def __init__(self, net: BallNet) -> None:
        super().__init__()
        self.net = net

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return infer(self.net, images, flip=True)


def infer(net: BallNet, images: torch.Tensor, flip: bool = False) -> torch.Tensor:
    """Head outputs (B, 5, H / 8, W / 8); ``flip``: averaged with those of the mirrored images
    (test-time flip, as CenterNet's): heatmap probabilities and log sizes averaged, the x
    offset of the mirrored image's cell ix' = W/8 - 1 - ix is 1 - ox. Twice the compute."""
    out = net(images)
    if not flip:
        return out
    mirrored = net(images.flip(-1)).flip(-1)
    prob = (torch.sigmoid(out[:, 0]) + torch.sigmoid(mirrored[:, 0])) / 2
    offset_x = (torch.sigmoid(out[:, 1]) + 1.0 - torch.sigmoid(mirrored[:, 1])) / 2
    offset_y = (torch.sigmoid(out[:, 2]) + torch.sigmoid(mirrored[:, 2])) / 2
    logit = lambda p: torch.logit(p, eps=1e-6)  # noqa: E731
    size = (out[:, 3:5] + mirrored[:, 3:5]) / 2
    return torch.cat([logit(prob)[:, None], logit(offset_x)[:, None], logit(offset_y)[:, None], size], dim=1)


def onnx_graph(net: BallNet, height: int, width: int, flip: bool = FLIP_TEST) -> bytes:
    """The network as one ONNX graph, images (batch, 3, height, width) -> head outputs (with
    ``flip``: :func:`infer`'s test-time flip inside)."""
    net.eval()
    module = FlipTest(net).eval() if flip else net
    buffer = io.BytesIO()
    torch.onnx.export(
        module, torch.zeros(1, 3, height, width), buffer, input_names=["image"], output_names=["head"],
        dynamic_axes={"image": {0: "batch"}, "head": {0: "batch"}}, dynamo=False,
    )  # fmt: skip
    return buffer.getvalue()


Engine = Literal["torch", "onnxruntime"]
ENGINES: tuple[str, ...] = get_args(Engine)


def decode(output: torch.Tensor, k: int = 5) -> list[list[tuple[np.ndarray, float]]]:
    """Per image, up to ``k`` (box (x0, y0, x1, y1) px, score) pairs, best first."""
    prob = torch.sigmoid(output[:, 0])
    peaks = prob * (nn.functional.max_pool2d(prob[:, None], 3, 1, 1)[:, 0] == prob)
    n, gh, gw = prob.shape
    scores, cells = peaks.flatten(1).topk(min(k, gh * gw), dim=1)
    results = []
    for i in range(n):
        found = []
        for score, c in zip(scores[i].tolist(), cells[i].tolist(), strict=True):
            iy, ix = divmod(c, gw)
            ox, oy = torch.sigmoid(output[i, 1:3, iy, ix]).tolist()
            w, h = torch.exp(output[i, 3:5, iy, ix]).tolist()
            cx, cy = (ix + ox) * STRIDE, (iy + oy) * STRIDE
            found.append((np.array([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]), float(score)))
        results.append(found)
    return results


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two (x0, y0, x1, y1) boxes."""
    w = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    h = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = w * h
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def average_precision(
    detections: list[list[tuple[np.ndarray, float]]], truths: list[np.ndarray | None], iou_threshold: float = 0.5
) -> float:
    """AP of one class (all-point interpolation, as VOC 2010+ and COCO's per-threshold AP).

    Each image has at most one true box; a detection is a true positive when it is the
    first to reach ``iou_threshold`` with its image's box, every other one is a false
    positive (duplicates and detections in images without a ball included).
    """
    scored = []
    for dets, truth in zip(detections, truths, strict=True):
        matched = False
        for box, score in sorted(dets, key=lambda d: -d[1]):
            hit = truth is not None and not matched and iou(box, truth) >= iou_threshold
            matched |= hit
            scored.append((score, hit))
    positives = sum(t is not None for t in truths)
    if positives == 0:
        raise ValueError("average_precision needs at least one true box")
    scored.sort(key=lambda s: -s[0])
    hits = np.array([h for _, h in scored], dtype=float)
    tp, fp = np.cumsum(hits), np.cumsum(1.0 - hits)
    recall = np.concatenate([[0.0], tp / positives])
    precision = np.concatenate([[1.0], tp / np.maximum(tp + fp, 1e-12)])
    for i in range(len(precision) - 2, -1, -1):  # precision envelope
        precision[i] = max(precision[i], precision[i + 1])
    return float(np.sum((recall[1:] - recall[:-1]) * precision[1:]))


def to_input(images: np.ndarray) -> torch.Tensor:
    """(B, H, W, 3) uint8 RGB -> (B, 3, H, W) float in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float() / 255.0


class BallDetector:
    """A trained :class:`BallNet` for inference: RGB frames in, scored boxes out; ``engine`` runs
    the network (module docstring), ``threads`` are the onnxruntime engine's intra-op threads (the
    torch engine uses the process's, ``torch.set_num_threads``)."""

    def __init__(
        self, net: BallNet, image_size: tuple[int, int], min_score: float = 0.3, validation: dict | None = None,
        flip_test: bool = FLIP_TEST, engine: Engine = "torch", threads: int = 1,
    ) -> None:  # fmt: skip
        if engine not in ENGINES:
            raise ValueError(f"detector engine {engine!r} is not one of {', '.join(ENGINES)}")
        if threads < 1:
            raise ValueError(f"detector threads must be >= 1, got {threads}")
        self.net = net.eval()
        self.flip_test = flip_test
        """Test-time flip (:func:`infer`); the onnxruntime engine's graph holds the value given here."""
        self.engine: Engine = engine
        """What runs the network: ``torch`` or ``onnxruntime`` (module docstring)."""
        self.width, self.height = image_size
        self._session = None
        if engine == "onnxruntime":  # built now, not in the first frame's control period
            import onnxruntime as ort

            options = ort.SessionOptions()
            options.intra_op_num_threads = threads
            with torch.no_grad():
                graph = onnx_graph(net, self.height, self.width, flip_test)
            self._session = ort.InferenceSession(graph, options, providers=["CPUExecutionProvider"])
        self.validation = validation or {}
        """The checkpoint's validation metrics (AP, box-corner error in px of its images)."""
        self.min_score = min_score

    @staticmethod
    def load(
        path: str, min_score: float = 0.3, flip_test: bool = FLIP_TEST, engine: Engine = "torch", threads: int = 1
    ) -> BallDetector:
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)  # plain data: no code runs
        except Exception as exc:  # unreadable or not a torch file: one clear error
            raise ValueError(f"{path!r} is not a dexdribbler detector checkpoint ({exc})") from exc
        if not isinstance(state, dict) or state.get("format") != FORMAT:
            raise ValueError(f"{path!r} is not a dexdribbler detector checkpoint (format {FORMAT!r})")
        net = BallNet(width=state["width"])
        net.load_state_dict(state["state_dict"])
        return BallDetector(net, tuple(state["image_size"]), min_score, state.get("val"), flip_test, engine, threads)

    @torch.inference_mode()
    def head(self, images: np.ndarray) -> torch.Tensor:
        """(B, H, W, 3) uint8 frames -> head outputs (B, 5, H / 8, W / 8) by ``engine``."""
        x = to_input(images)
        if self._session is None:
            return infer(self.net, x, self.flip_test)
        return torch.from_numpy(self._session.run(None, {"image": x.contiguous().numpy()})[0])

    @torch.inference_mode()
    def detect(self, images: np.ndarray) -> list[tuple[np.ndarray, float] | None]:
        """(B, H, W, 3) uint8 frames -> per frame the best box and score, or None below
        ``min_score``."""
        if images.shape[1:3] != (self.height, self.width):
            raise ValueError(f"frames must be {self.height} x {self.width} px, got {images.shape[1:3]}")
        best = [found[0] if found else None for found in decode(self.head(images), k=1)]
        return [b if b is not None and b[1] >= self.min_score else None for b in best]
