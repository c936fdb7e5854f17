"""``dexdribbler perception train`` and ``perception detect``: the ball detector's training,
its held-out evaluation (mAP@0.5), its ONNX export and boxes drawn on images.

Training reads a ``perception dataset`` folder (``boxes.json``), augments with horizontal
flips (both cameras are mounted on the robot's symmetry plane) and brightness/contrast
jitter, and keeps the checkpoint with the best validation AP@0.5. Files in ``--out``:
``detector.pt`` (best), ``detector.onnx`` (the same network for onboard inference),
``metrics.json`` and ``training.csv`` (per epoch), all written atomically.
"""

from __future__ import annotations

import csv
import io
import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from dexdribbler.perception.detector import (
    FLIP_TEST,
    FORMAT,
    BallDetector,
    BallNet,
    average_precision,
    decode,
    encode,
    infer,
    iou,
    loss,
    onnx_graph,
    to_input,
)
from dexdribbler.utils.atomic import atomic_path, writable_folder, write_json_atomic, write_text_atomic


@dataclass
class DetectorTrainCfg:
    """``dexdribbler perception train``.

    Attributes:
        data: one or more ``perception dataset`` folders (of one image size); their train
            splits train, their val splits pick the best epoch.
        out: folder for detector.pt, detector.onnx, metrics.json and training.csv.
        epochs: passes over the training split.
        batch_size: images per step.
        learning_rate: initial Adam step (cosine decay to 5 % of it).
        width: channel width of the network.
        seed: seed of initialisation, shuffling and augmentation.
        threads: torch threads (default: torch's choice).
        test_data: optional second dataset (another seed) for a test AP that no choice
            during training has seen (the validation split picks the best epoch).
        init: start from this detector.pt (fine-tuning; its width is used) instead of
            random weights.
    """

    data: tuple[str, ...] = ("perception_data",)
    out: str = "perception_detector"
    epochs: int = 30
    batch_size: int = 16
    learning_rate: float = 3e-3
    width: int = 24
    seed: int = 0
    threads: int | None = None
    test_data: str | None = None
    init: str | None = None

    def __post_init__(self) -> None:
        if isinstance(self.data, str):
            self.data = (self.data,)
        if not self.data:
            raise ValueError("--data needs at least one dataset folder")
        if self.init is not None and not Path(self.init).is_file():
            raise ValueError(f"--init {self.init!r} is not a file")
        for name in ("epochs", "batch_size", "width"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        if self.learning_rate <= 0:
            raise ValueError(f"--learning-rate must be > 0, got {self.learning_rate}")


def read_image(path: str | Path) -> np.ndarray:
    """An image as BGR uint8 (H, W, 3); a missing or unreadable file raises a ValueError naming it."""
    import cv2

    image = cv2.imread(str(path))
    if image is None:
        raise ValueError(f"image {str(path)!r} could not be read (missing, or not a PNG/JPEG image)")
    return image


def load_splits(folders: tuple[str, ...], split: str | None) -> tuple[np.ndarray, list[np.ndarray | None], list[str]]:
    """:func:`load_split` of several dataset folders, concatenated (one image size)."""
    parts = [load_split(Path(folder), split) for folder in folders]
    sizes = {part[0].shape[1:3] for part in parts}
    if len(sizes) > 1:
        raise ValueError(f"dataset folders {folders} hold images of different sizes {sorted(sizes)}")
    images = np.concatenate([part[0] for part in parts])
    return images, [b for part in parts for b in part[1]], [c for part in parts for c in part[2]]


def load_split(data: Path, split: str | None) -> tuple[np.ndarray, list[np.ndarray | None], list[str]]:
    """Images (N, H, W, 3) uint8 RGB, boxes (or None) and cameras of one split (None: all)."""

    index = data / "boxes.json"
    if not index.is_file():
        raise ValueError(f"{str(data)!r} is not a perception dataset folder (no boxes.json)")
    try:
        records = [r for r in json.loads(index.read_text())["records"] if split is None or r["split"] == split]
    except (json.JSONDecodeError, KeyError, TypeError) as err:
        raise ValueError(
            f"{str(index)!r} is not a dataset index (records with image, box_px, camera, split): {err}"
        ) from err
    if not records:
        raise ValueError(f"dataset {str(data)!r} has no {split!r} images")
    images = np.stack([read_image(data / r["image"])[..., ::-1] for r in records])
    boxes = [None if r["box_px"] is None else np.asarray(r["box_px"], dtype=float) for r in records]
    return images, boxes, [r["camera"] for r in records]


def _augment(
    images: np.ndarray, boxes: list[np.ndarray | None], rng: np.random.Generator
) -> tuple[np.ndarray, list[np.ndarray | None]]:
    width = images.shape[2]
    out_images, out_boxes = images.astype(np.float32), list(boxes)
    for i in range(len(images)):
        if rng.random() < 0.5:
            out_images[i] = out_images[i, :, ::-1]
            if out_boxes[i] is not None:
                x0, y0, x1, y1 = out_boxes[i]
                out_boxes[i] = np.array([width - x1, y0, width - x0, y1])
        gain, bias = rng.uniform(0.6, 1.4), rng.uniform(-25, 25)
        out_images[i] = out_images[i] * gain + bias
    return np.clip(out_images, 0, 255).astype(np.uint8), out_boxes


SIZE_BUCKETS_PX: tuple[tuple[float, float], ...] = ((0, 16), (16, 32), (32, 64), (64, float("inf")))
"""Ball sizes sqrt(w h) (px of the detector's images) for the per-size recall."""


@torch.inference_mode()
def evaluate(
    net: BallNet, images: np.ndarray, boxes: list[np.ndarray | None], batch: int = 32, flip: bool = False
) -> dict[str, object]:
    """AP@0.5 and AP@0.5:0.95 (COCO's mean over 10 thresholds) on held-out images, and the
    RMS error of the box corners (px of these images) of the best detection where it
    matches the true box with IoU >= 0.5 (the box noise the observer's geometric R needs),
    and the share of balls whose best detection reaches IoU >= 0.5, by ball size."""
    net.eval()
    detections = []
    for start in range(0, len(images), batch):
        detections += decode(infer(net, to_input(images[start : start + batch]), flip), k=5)
    ap50 = average_precision(detections, boxes, 0.5)
    coco = float(np.mean([average_precision(detections, boxes, t) for t in np.arange(0.5, 0.96, 0.05)]))
    corner_errors = [
        dets[0][0] - truth
        for dets, truth in zip(detections, boxes, strict=True)
        if truth is not None and dets and iou(dets[0][0], truth) >= 0.5
    ]
    corner_rmse = float(np.sqrt(np.mean(np.square(corner_errors)))) if corner_errors else float("nan")
    recall_by_size = {}
    for low, high in SIZE_BUCKETS_PX:
        hits = [
            bool(dets) and iou(dets[0][0], truth) >= 0.5
            for dets, truth in zip(detections, boxes, strict=True)
            if truth is not None and low <= np.sqrt((truth[2] - truth[0]) * (truth[3] - truth[1])) < high
        ]
        if hits:
            recall_by_size[f"{low:g}-{high:g}px"] = {"balls": len(hits), "recall50": float(np.mean(hits))}
    return {"ap50": ap50, "ap50_95": coco, "corner_rmse_px": corner_rmse, "top1_recall50_by_size": recall_by_size}


def cpu_time_per_frame_ms(net: BallNet, height: int, width: int, repeats: int = 20, flip: bool = False) -> float:
    """Median wall time of one frame (batch 1) through the network (``flip``: and its mirror) on this CPU."""
    net.eval()
    frame = torch.rand(1, 3, height, width)
    times = []
    with torch.inference_mode():
        for i in range(repeats + 3):
            start = time.perf_counter()
            infer(net, frame, flip)
            if i >= 3:
                times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def export_onnx(net: BallNet, height: int, width: int, path: Path, flip: bool = FLIP_TEST) -> None:
    """One ONNX graph from images to head outputs (with ``flip``: the test-time flip inside)."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(onnx_graph(net, height, width, flip))


def train_detector(cfg: DetectorTrainCfg, progress: bool = True) -> dict[str, object]:
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    out = writable_folder(cfg.out)
    train_images, train_boxes, _ = load_splits(cfg.data, "train")
    val_images, val_boxes, val_cameras = load_splits(cfg.data, "val")
    height, width = train_images.shape[1:3]
    if height % 8 or width % 8:
        raise ValueError(f"image size {width} x {height} px must be a multiple of 8 (the detector's stride)")
    if cfg.init is None:
        net, net_width = BallNet(width=cfg.width), cfg.width
    else:
        start_from = BallDetector.load(cfg.init)
        if (start_from.width, start_from.height) != (width, height):
            raise ValueError(f"--init {cfg.init!r} takes {start_from.width} x {start_from.height} px images, "
                             f"the data is {width} x {height}")  # fmt: skip
        net, net_width = start_from.net, start_from.net.width
        net.train()
    optimizer = torch.optim.Adam(net.parameters(), lr=cfg.learning_rate)
    steps_per_epoch = max(1, len(train_images) // cfg.batch_size)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(
        optimizer, cfg.epochs * steps_per_epoch, cfg.learning_rate / 20
    )
    rows, best, start = [], -1.0, time.perf_counter()
    for epoch in range(1, cfg.epochs + 1):
        net.train()
        order = rng.permutation(len(train_images))
        totals = {"total": 0.0, "heatmap": 0.0, "box": 0.0}
        for step in range(steps_per_epoch):
            ids = order[step * cfg.batch_size : (step + 1) * cfg.batch_size]
            images, boxes = _augment(train_images[ids], [train_boxes[i] for i in ids], rng)
            losses = loss(net(to_input(images)), encode(boxes, height, width))
            optimizer.zero_grad()
            losses["total"].backward()
            optimizer.step()
            schedule.step()
            for key in totals:
                totals[key] += float(losses[key].detach()) / steps_per_epoch
        metrics = evaluate(net, val_images, val_boxes)
        elapsed = time.perf_counter() - start
        scalars = {k: v for k, v in metrics.items() if isinstance(v, float)}
        rows.append({"epoch": epoch, **{f"loss_{k}": v for k, v in totals.items()}, **scalars, "wall_s": elapsed})
        if float(metrics["ap50"]) > best:  # type: ignore[arg-type]
            best = float(metrics["ap50"])  # type: ignore[arg-type]
            state = {"format": FORMAT, "state_dict": net.state_dict(), "width": net_width,
                     "image_size": [width, height], "epoch": epoch, "val": metrics}  # fmt: skip
            with atomic_path(out / "detector.pt") as tmp:
                torch.save(state, tmp)
        if progress:
            eta = elapsed / epoch * (cfg.epochs - epoch)
            rate = epoch * steps_per_epoch * cfg.batch_size / elapsed
            print(f"  epoch {epoch}/{cfg.epochs} | loss {totals['total']:.3f} | val AP@0.5 {metrics['ap50']:.3f} "
                  f"AP@0.5:0.95 {metrics['ap50_95']:.3f} | {rate:.1f} images/s | ETA {eta:.0f} s",
                  file=sys.stderr, flush=True)  # fmt: skip
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
        write_text_atomic(out / "training.csv", buffer.getvalue())
    detector = BallDetector.load(str(out / "detector.pt"))
    final = evaluate(detector.net, val_images, val_boxes)  # as the epoch was picked: no flip
    final_flip = evaluate(detector.net, val_images, val_boxes, flip=True)
    per_camera = {}
    for camera in sorted(set(val_cameras)):
        keep = [i for i, c in enumerate(val_cameras) if c == camera]
        if any(val_boxes[i] is not None for i in keep):
            per_camera[camera] = evaluate(detector.net, val_images[keep], [val_boxes[i] for i in keep])
    test = test_flip = None
    if cfg.test_data:
        test_images, test_boxes, _ = load_split(Path(cfg.test_data), None)
        counts = {"images": len(test_images), "images_with_ball": sum(b is not None for b in test_boxes)}
        test = {**evaluate(detector.net, test_images, test_boxes), **counts}
        test_flip = {**evaluate(detector.net, test_images, test_boxes, flip=True), **counts}
    export_onnx(detector.net, height, width, out / "detector.onnx")
    summary = {
        "val": final,
        "val_flip_test": final_flip,
        "val_per_camera": per_camera,
        "test": test,
        "test_flip_test": test_flip,
        "best_epoch": int(torch.load(out / "detector.pt", weights_only=True)["epoch"]),
        "val_images": len(val_images),
        "val_images_with_ball": sum(b is not None for b in val_boxes),
        "train_images": len(train_images),
        "image_size_px": [width, height],
        "parameters": sum(p.numel() for p in detector.net.parameters()),
        "cpu_ms_per_frame": cpu_time_per_frame_ms(detector.net, height, width),
        "cpu_ms_per_frame_flip_test": cpu_time_per_frame_ms(detector.net, height, width, flip=True),
        "torch_threads": torch.get_num_threads(),
        "train_wall_s": time.perf_counter() - start,
        "settings": asdict(cfg),
    }
    write_json_atomic(out / "metrics.json", summary)
    return summary


def main_train(cfg: DetectorTrainCfg) -> dict[str, object]:
    summary = train_detector(cfg)
    for name, images in (("val", "held-out"), ("test", "test")):
        for suffix, mode in (("", "plain"), ("_flip_test", "flip test")):
            result = summary[name + suffix]
            if result:
                print(f"{name} AP@0.5 {result['ap50']:.3f}, AP@0.5:0.95 {result['ap50_95']:.3f} ({mode}) on the "  # type: ignore[index]
                      f"{images} images")  # fmt: skip
    print(f"{summary['cpu_ms_per_frame']:.1f} ms per frame on the CPU ({summary['cpu_ms_per_frame_flip_test']:.1f} "
          f"with the flip test); written to {cfg.out}/")  # fmt: skip
    return summary


@dataclass
class DetectCfg:
    """``dexdribbler perception detect``: boxes drawn on images.

    Attributes:
        model: a detector.pt from ``perception train``.
        images: image files (the size the detector was trained on).
        out: folder for the annotated copies and detections.json.
        min_score: boxes below this score are not drawn.
        flip_test: average each image's outputs with its mirror image's (twice the compute).
    """

    model: str = "perception_detector/detector.pt"
    images: tuple[str, ...] = ()
    out: str = "detections"
    min_score: float = 0.3
    flip_test: bool = FLIP_TEST


def main_detect(cfg: DetectCfg) -> dict[str, object]:
    import cv2

    if not cfg.images:
        raise ValueError("--images needs at least one image file")
    missing = [p for p in cfg.images if not Path(p).is_file()]
    if missing:
        raise ValueError(f"image files not found: {missing}")
    detector = BallDetector.load(cfg.model, cfg.min_score, cfg.flip_test)
    out, results = writable_folder(cfg.out), {}
    for count, path in enumerate(cfg.images, 1):
        image = read_image(path)
        found = detector.detect(image[None, ..., ::-1])[0]
        if found is not None:
            x0, y0, x1, y1 = (round(float(v)) for v in found[0])
            cv2.rectangle(image, (x0, y0), (x1, y1), (0, 0, 255), 2)
            cv2.putText(image, f"ball {found[1]:.2f}", (x0, max(12, y0 - 4)), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                        (0, 0, 255), 1)  # fmt: skip
        with atomic_path(out / Path(path).name) as tmp:
            cv2.imwrite(str(tmp), image)
        results[path] = None if found is None else {"box_px": found[0].tolist(), "score": found[1]}
        print(f"  {count}/{len(cfg.images)} {path}: {'no ball' if found is None else f'ball {found[1]:.2f}'}",
              file=sys.stderr)  # fmt: skip
    write_json_atomic(out / "detections.json", results)
    return results


@dataclass
class ScoreCfg:
    """``dexdribbler perception score``: a detector's AP on a dataset folder.

    Attributes:
        model: a detector.pt from ``perception train``.
        data: one or more ``perception dataset`` folders (every image of them, both splits).
        split: only this split (train or val); default: all images.
        flip_test: average each image's outputs with its mirror image's (twice the compute).
    """

    model: str = "perception_detector/detector.pt"
    data: tuple[str, ...] = ("perception_test",)
    split: str | None = None
    flip_test: bool = FLIP_TEST

    def __post_init__(self) -> None:
        if isinstance(self.data, str):
            self.data = (self.data,)
        if not self.data:
            raise ValueError("--data needs at least one dataset folder")


def main_score(cfg: ScoreCfg) -> dict[str, object]:
    detector = BallDetector.load(cfg.model)
    images, boxes, cameras = load_splits(cfg.data, cfg.split)
    if images.shape[1:3] != (detector.height, detector.width):
        raise ValueError(f"dataset images are {images.shape[2]} x {images.shape[1]} px, the detector takes "
                         f"{detector.width} x {detector.height}")  # fmt: skip
    flip = cfg.flip_test
    result: dict[str, object] = {"all": evaluate(detector.net, images, boxes, flip=flip), "images": len(images),
                                 "images_with_ball": sum(b is not None for b in boxes), "flip_test": flip}  # fmt: skip
    for camera in sorted(set(cameras)):
        keep = [i for i, c in enumerate(cameras) if c == camera]
        if any(boxes[i] is not None for i in keep):
            result[camera] = evaluate(detector.net, images[keep], [boxes[i] for i in keep], flip=flip)
    result["cpu_ms_per_frame"] = cpu_time_per_frame_ms(detector.net, *images.shape[1:3], flip=flip)
    print(json.dumps(result, indent=1))
    return result
