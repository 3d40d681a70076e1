"""Training and honest evaluation of the tile CNN (``detector/tile_cnn.py``) on two camera domains.

Data.
- drone-sky: every labelled tile, weighted by labeller agreement (``train.agreement_weights``);
- CCSN photos (Zhang et al. 2018, "CloudNet", GRL 45:8665, doi:10.1029/2018GL077787): one genus per
  photo, no tile labels.  A photo of a non-cumuliform genus (Ci, Cs, As, Ns, St, Ct) makes all its
  tiles negative; a Cu or Cb photo is a bag of tiles of which several are cumuliform (multiple-instance
  learning: the bag's logit is the mean of its ``BAG_TOP_K`` highest tile logits, since a photo named
  for its cumulus shows it over more than one of twelve tiles).  The ambiguous genera (Sc, Ac, Cc) are
  left out of training.  Near-duplicate photos (``near_duplicates.tsv``) form one group, so a pair
  never straddles a split.

Frame context.  Training batches are whole units (one copy of a frame or photo), so a context network
(``CONTEXT``) learns each tile beside the mean descriptor of its own frame, as the detector runs it.

Camera invariance.  White balance, exposure and gamma cancel in the input normalisation; contrast,
saturation, blur, sensor noise, JPEG compression, and (for clipping) white balance and exposure again
are drawn at random for ``AUGMENTED_COPIES`` copies of every frame and photo, plus mirror images; the
photos' copies are also cropped (``PHOTO_CROP``), so their tiles fall on other parts of the sky.

Honest figures.  ``FROZEN_VIDEOS`` and the CCSN groups whose digest puts them in ``frozen_group`` were
declared before any network was trained; nothing is tuned on them.  Choices (architecture, epochs,
augmentation, weights) were made on grouped cross-validation of the rest (``cross_validate``), so those
figures are *selection* figures; the frozen set is scored once, by the model trained on everything else,
which is the model that ships.

PyTorch is needed here only (the ``cnn`` extra); the aircraft runs the exported arrays in numpy.
"""

from __future__ import annotations

import csv
import datetime as dt
import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import cv2
import numpy as np

from soarguide.detector.canny_hough import prepare_frame
from soarguide.detector.tile_cnn import (TILE_H, TILE_W, TileCnn, frame_tiles, self_check_features,
                                         self_check_input)
from soarguide.detector.tile_features import FEATURE_NAMES, tile_features
from soarguide.evaluation.datasets import TileDataset, load_class_dataset
from soarguide.evaluation.photos import CCSN_CLASSES, PhotoScore, report
from soarguide.evaluation.rethreshold import balanced_accuracy
from soarguide.evaluation.train import TrainingUnavailable, agreement_weights
from soarguide.settings import DetectorSettings
from soarguide.sources import read_image

# Declared before the first network was trained (2026-12-17), never tuned on: two whole drone videos
# (every fifth of the sorted eleven, from the third) and a fifth of the CCSN photo groups.
FROZEN_VIDEOS = ("DJI_0040", "DJI_0277")
AUGMENTED_COPIES = 3
PHOTO_CROP: tuple[float, float] | None = (0.7, 1.0)   # side fraction of a photo's augmented copies; None: whole
CHANNELS = (8, 16, 24)
# Hand features (detector/tile_features.py, no line/circle counts) beside the pooled maps; () for none.
WIDE_FEATURES: tuple[str, ...] = tuple(n for n in FEATURE_NAMES if n not in ("lines", "circles"))
EPOCHS = 24
CONTEXT = True                 # each tile also sees its frame's mean descriptor (tile_cnn.py)
HIDDEN = 0                     # units of a hidden layer before the output; 0 for none
UNITS_PER_STEP = 22            # frames / photos per training step, shared by the domains (about 256 tiles)
BAG_TOP_K = 3                  # a Cu/Cb photo's bag logit: mean of its 3 highest tile logits (of 12)
BAG_SOFTMAX_R = 4.0            # soft maximum sharpness for a Cu/Cb photo's bag logit when BAG_TOP_K is 0
CCSN_NEGATIVE_WEIGHT = 1.0     # per tile (within the CCSN half of each batch)
CCSN_BAG_WEIGHT = 1.0          # per Cu/Cb photo, spread over its tiles (bags are averaged per step)
CCSN_BAG_SHARE = 1.0           # the bags' loss against one domain's tile batch


def frozen_group(group: str) -> bool:
    """True for the CCSN groups in the frozen set (a fifth, by a digest of the group's name)."""
    return hashlib.sha1(group.encode()).digest()[0] % 5 == 0


def _torch():
    try:
        import torch
    except ImportError:
        raise TrainingUnavailable("training the CNN needs PyTorch: pip install 'soarguide[cnn]' "
                                  "(torch==2.13.0, the CPU build)") from None
    return torch


# ---------------------------------------------------------------- data
def augment(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One random camera: white balance, exposure, gamma, contrast, saturation, blur, noise, JPEG."""
    f = img.astype(np.float32)
    f *= rng.uniform(0.85, 1.15, 3) * rng.uniform(0.6, 1.5)
    f = 255.0 * (np.clip(f, 0, 255) / 255.0) ** rng.uniform(0.75, 1.3)
    m = f.mean()
    f = (f - m) * rng.uniform(0.7, 1.2) + m
    out = np.clip(f, 0, 255).astype(np.uint8)
    hsv = cv2.cvtColor(out, cv2.COLOR_BGR2HSV)
    hsv[..., 1] = np.clip(hsv[..., 1] * rng.uniform(0.55, 1.45), 0, 255).astype(np.uint8)
    out = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)
    if rng.random() < 0.5:
        out = cv2.GaussianBlur(out, (0, 0), rng.uniform(0.3, 2.0))
    if rng.random() < 0.5:
        out = np.clip(out + rng.normal(0, rng.uniform(1, 8), out.shape), 0, 255).astype(np.uint8)
    if rng.random() < 0.5:
        ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(25, 95))])
        out = cv2.imdecode(buf, cv2.IMREAD_COLOR) if ok else out
    return out


def random_crop(img: np.ndarray, rng: np.random.Generator, side: tuple[float, float]) -> np.ndarray:
    """A crop of ``side`` (min, max) of each dimension at a random place: another framing of the same sky, so
    a photo's tiles fall on other parts of it (used on the photos, whose one label survives a crop)."""
    h, w = img.shape[:2]
    k = rng.uniform(*side)
    ch, cw = max(1, int(round(h * k))), max(1, int(round(w * k)))
    y, x = int(rng.integers(0, h - ch + 1)), int(rng.integers(0, w - cw + 1))
    return img[y:y + ch, x:x + cw]


def _tiles_of(image: np.ndarray, settings: DetectorSettings) -> tuple[np.ndarray, np.ndarray]:
    """(network input tiles, raw hand features (T, len(FEATURE_NAMES))) of a frame's analysed tiles."""
    bgr, grid, analysed_h = prepare_frame(image, settings)
    zeros = np.zeros((grid.analysed_rows, grid.cols))
    raw = tile_features(bgr[:analysed_h], grid, zeros, zeros, 4).reshape(grid.analysed_rows * grid.cols, -1)
    return frame_tiles(bgr[:analysed_h], grid), raw.astype(np.float32)


@dataclass
class Samples:
    """Tiles (N, TILE_H, TILE_W, 3) float16 with, per tile: label (1, 0, or -1 inside a positive bag),
    weight, bag index (-1 for none), domain ('drone' / 'ccsn'), group (video or photo group), copy
    (0 original, 1.. augmented) and frozen flag."""
    x: np.ndarray
    f: np.ndarray           # (N, len(FEATURE_NAMES)) raw hand features (no line/circle counts)
    label: np.ndarray
    weight: np.ndarray
    bag: np.ndarray
    domain: np.ndarray
    group: np.ndarray
    copy: np.ndarray
    frozen: np.ndarray
    source: np.ndarray      # frame / photo path per tile


def ccsn_groups(root: Path, paths: list[Path]) -> dict[Path, str]:
    """Each photo's group: near-duplicate pairs joined (union-find), named by the first member's path."""
    parent = {p: p for p in paths}

    def find(p: Path) -> Path:
        while parent[p] != p:
            parent[p] = parent[parent[p]]
            p = parent[p]
        return p
    tsv = root / "near_duplicates.tsv"
    if tsv.is_file():
        with tsv.open(newline="") as fh:
            for row in csv.DictReader(fh, delimiter="\t"):
                a, b = root / row["path_a"], root / row["path_b"]
                if a in parent and b in parent:
                    ra, rb = find(a), find(b)
                    parent[max(ra, rb)] = min(ra, rb)
    return {p: str(find(p).relative_to(root)) for p in paths}


def build_samples(drone: TileDataset | None, ccsn_root: Path | None, settings: DetectorSettings,
                  copies: int = AUGMENTED_COPIES, seed: int = 0,
                  progress: Callable[[int], None] | None = None) -> Samples:
    rng = np.random.default_rng(seed)
    parts: dict[str, list] = {k: [] for k in Samples.__dataclass_fields__}

    def add(both: tuple[np.ndarray, np.ndarray], label, weight, bag, domain, group, copy, frozen, source) -> None:
        tiles, feats = both
        n = len(tiles)
        parts["x"].append(tiles.astype(np.float16))
        parts["f"].append(feats)
        for key, value in (("label", label), ("weight", weight), ("bag", bag)):
            parts[key].append(np.broadcast_to(np.asarray(value, np.float32 if key == "weight" else np.int32), (n,)))
        for key, value in (("domain", domain), ("group", group), ("source", source)):
            parts[key].append(np.full(n, value, dtype=object))
        parts["copy"].append(np.full(n, copy, np.int16))
        parts["frozen"].append(np.full(n, frozen, bool))

    bags = 0
    if drone is not None:
        rows = drone.grid.rows - drone.grid.excluded_bottom_rows
        for frame in drone.frames:
            image = read_image(frame.path)
            labels = frame.labels[:rows].reshape(-1)
            votes = frame.votes[:rows].reshape(-1) if frame.votes is not None else np.full(labels.shape, -1)
            keep = labels >= 0
            weight = agreement_weights(votes) * keep
            for copy in range(copies + 1):
                img = image if copy == 0 else augment(image, rng)
                if copy and rng.random() < 0.5:
                    img = cv2.flip(img, 1)
                    order = np.arange(labels.size).reshape(rows, -1)[:, ::-1].reshape(-1)
                else:
                    order = np.arange(labels.size)
                tiles, feats = _tiles_of(img, settings)
                back = np.argsort(order)
                add((tiles[back][keep], feats[back][keep]), labels[keep], weight[keep], -1, "drone", frame.video, copy,
                    frame.video in FROZEN_VIDEOS, str(frame.path))
            if progress:
                progress(1)
    if ccsn_root is not None:
        for p, _cls, positive, g, image in training_photos(ccsn_root, progress):
            for copy in range(copies + 1):
                img = image if copy == 0 or not PHOTO_CROP else random_crop(image, rng, PHOTO_CROP)
                img = img if copy == 0 else augment(img, rng)
                if copy and rng.random() < 0.5:
                    img = cv2.flip(img, 1)
                tiles = _tiles_of(img, settings)
                if positive:
                    add(tiles, -1, CCSN_BAG_WEIGHT / len(tiles[0]), bags, "ccsn", g, copy, frozen_group(g), str(p))
                    bags += 1
                else:
                    add(tiles, 0, CCSN_NEGATIVE_WEIGHT, -1, "ccsn", g, copy, frozen_group(g), str(p))
    return Samples(**{k: np.concatenate(v) for k, v in parts.items()})


def training_photos(root: Path, progress: Callable[[int], None] | None = None):
    """(path, genus, cumuliform?, near-duplicate group, image) of every CCSN photo a head trains on: Cu/Cb
    positive bags, Ci/Cs/As/Ns/St/Ct negatives; the ambiguous genera (Sc, Ac, Cc) and unreadable files are
    skipped.  ``progress(n)`` counts every photo, skipped or not."""
    ds = load_class_dataset(root)
    groups = ccsn_groups(root, [p for c in ds.classes.values() for p in c])
    for cls, photos in ds.classes.items():
        positive = cls in CCSN_CLASSES["cumuliform"]
        if not positive and cls not in CCSN_CLASSES["not_cumuliform"]:
            if progress:
                progress(len(photos))
            continue            # ambiguous genera: not trained on
        for p in photos:
            image = read_image(p)
            if image is not None:
                yield p, cls, positive, groups[p], image
            if progress:
                progress(1)


# ---------------------------------------------------------------- network
def unit_ids(s: Samples) -> np.ndarray:
    """Per tile, the index of its *unit*: one copy of one frame or photo, the tiles the detector sees together
    (``build_samples`` adds each unit's tiles as one contiguous block)."""
    start = np.ones(len(s.label), bool)
    start[1:] = (s.source[1:] != s.source[:-1]) | (s.copy[1:] != s.copy[:-1])
    return np.cumsum(start) - 1


def make_network(torch, n_features: int = 0):
    nn = torch.nn

    class Net(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            c1, c2, c3 = CHANNELS
            self.convs = nn.ModuleList([nn.Conv2d(3, c1, 3, padding=1), nn.Conv2d(c1, c2, 3, padding=1),
                                        nn.Conv2d(c2, c3, 3, padding=1)])
            width = (2 * c3 + n_features) * (2 if CONTEXT else 1)
            self.hidden = nn.Linear(width, HIDDEN) if HIDDEN else None
            self.fc = nn.Linear(HIDDEN or width, 1)
            self.n_features = n_features

        def forward(self, x, f=None, unit=None):
            """x: (N, H, W, 3), channels last as in numpy; f: (N, F); unit: (N,) int64 index of each tile's
            frame within the batch (None: all one frame)."""
            x = x.permute(0, 3, 1, 2)
            for k, conv in enumerate(self.convs):
                x = torch.relu(conv(x))
                if k < len(self.convs) - 1:
                    x = torch.nn.functional.max_pool2d(x, 2)
            h = torch.cat([x.mean(dim=(2, 3)), x.amax(dim=(2, 3))] + ([f] if self.n_features else []), dim=1)
            if CONTEXT:
                unit = torch.zeros(len(h), dtype=torch.int64) if unit is None else unit
                n_units = int(unit.max()) + 1
                total = torch.zeros((n_units, h.shape[1])).index_add_(0, unit, h)
                count = torch.zeros(n_units).index_add_(0, unit, torch.ones(len(unit)))
                h = torch.cat([h, (total / count[:, None])[unit]], dim=1)
            if self.hidden is not None:
                h = torch.relu(self.hidden(h))
            return self.fc(h).squeeze(1)
    return Net()


def feature_constants(s: Samples, train: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mean, scale) of the log1p-transformed WIDE_FEATURES over the training tiles."""
    cols = [FEATURE_NAMES.index(n) for n in WIDE_FEATURES]
    z = np.log1p(np.maximum(s.f[train][:, cols], 0.0))
    scale = z.std(axis=0)
    return z.mean(axis=0).astype(np.float32), np.where(scale > 0, scale, 1.0).astype(np.float32)


def standardised_features(s: Samples, mean: np.ndarray, scale: np.ndarray) -> np.ndarray:
    cols = [FEATURE_NAMES.index(n) for n in WIDE_FEATURES]
    return ((np.log1p(np.maximum(s.f[:, cols], 0.0)) - mean) / scale).astype(np.float32)


class _Batches:
    """The tensors of a sample set and a forward pass over whole units."""

    def __init__(self, torch, s: Samples, net) -> None:
        self.torch = torch
        self.x = torch.from_numpy(s.x)      # float16 as stored; each batch is widened, not the whole set
        self.f = torch.from_numpy(standardised_features(s, net.feature_mean, net.feature_scale)) if WIDE_FEATURES \
            else torch.zeros((len(s.x), 0))
        self.unit = unit_ids(s)
        bounds = np.flatnonzero(np.diff(self.unit)) + 1
        self.members = np.split(np.arange(len(self.unit)), bounds)      # unit index -> its tile indices

    def logits(self, net, units: np.ndarray):
        """(logits of the units' tiles in order, the tile indices)."""
        idx = np.concatenate([self.members[u] for u in units])
        local = np.repeat(np.arange(len(units)), [len(self.members[u]) for u in units])
        return net(self.x[idx].float(), self.f[idx], self.torch.from_numpy(local)), idx


def fit(s: Samples, train: np.ndarray, seed: int = 0, epochs: int = EPOCHS,
        progress: Callable[[str], None] | None = None):
    """A network trained on the tiles where ``train`` is True (augmented copies included).

    Batches are made of whole units (frames, photos), so the frame context a tile is trained with is the
    one the detector gives it."""
    torch = _torch()
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    net = make_network(torch, len(WIDE_FEATURES))
    net.feature_mean, net.feature_scale = feature_constants(s, train) if WIDE_FEATURES else (np.zeros(0), np.ones(0))
    opt = torch.optim.Adam(net.parameters(), lr=3e-3, weight_decay=1e-4)
    data = _Batches(torch, s, net)
    unit = data.unit
    # Each step takes as many units from each domain (drone frames, CCSN negative photos), so the many CCSN
    # negatives do not drown the drone tiles (or the other way round), plus a share of the Cu/Cb bags.
    pools = [np.unique(unit[train & (s.label >= 0) & (s.domain == d)]) for d in ("drone", "ccsn")]
    pools = [p for p in pools if len(p)]
    bag_units = np.unique(unit[train & (s.bag >= 0)])
    per_pool = UNITS_PER_STEP // len(pools)
    steps = max(1, max(len(p) for p in pools) // per_pool)
    bags_per_step = max(1, int(round(len(bag_units) / steps))) if len(bag_units) else 0
    label = torch.from_numpy(s.label.astype(np.float32))
    weight = torch.from_numpy(s.weight.astype(np.float32))
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=3e-3, total_steps=epochs * steps)
    for epoch in range(epochs):
        orders = [rng.choice(p, steps * per_pool, replace=len(p) < steps * per_pool) for p in pools]
        bag_order = rng.choice(bag_units, steps * bags_per_step, replace=len(bag_units) < steps * bags_per_step) \
            if bags_per_step else bag_units
        total = 0.0
        for k in range(steps):
            loss = norm = 0.0
            for order in orders:      # each domain's batch weighs the same, whatever its sample weights
                logits, idx = data.logits(net, order[k * per_pool:(k + 1) * per_pool])
                w = weight[idx] / weight[idx].sum()
                loss = loss + (torch.nn.functional.binary_cross_entropy_with_logits(
                    logits, label[idx], reduction="none") * w).sum()
                norm = norm + 1.0
            chosen = bag_order[k * bags_per_step:(k + 1) * bags_per_step] if bags_per_step else []
            if len(chosen):
                logits, _ = data.logits(net, chosen)
                splits = torch.split(logits, [len(data.members[u]) for u in chosen])
                bag_logit = torch.stack([bag_logit_of(t) for t in splits])
                # The Cu/Cb bags weigh as much as one domain's tile batch times CCSN_BAG_SHARE.
                loss = loss + CCSN_BAG_SHARE * torch.nn.functional.binary_cross_entropy_with_logits(
                    bag_logit, torch.ones_like(bag_logit))
                norm = norm + CCSN_BAG_SHARE
            loss = loss / norm
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            total += float(loss.detach())
        if progress:
            progress(f"epoch {epoch + 1}/{epochs} loss {total / steps:.4f}")
    return net


def bag_logit_of(tile_logits):
    """A Cu/Cb photo's logit from its tiles': the mean of the ``BAG_TOP_K`` highest (a photo named for its
    cumulus shows it over several tiles), or with ``BAG_TOP_K`` 0 a soft maximum (at least one tile)."""
    t = tile_logits
    if BAG_TOP_K:
        return t.topk(min(BAG_TOP_K, len(t))).values.mean()
    return (BAG_SOFTMAX_R * t).logsumexp(0) / BAG_SOFTMAX_R - np.log(len(t)) / BAG_SOFTMAX_R


def export(net, threshold: float = 0.5) -> tuple[TileCnn, list[float]]:
    """The numpy model and the logits torch gives for the self-check input (one frame of tiles)."""
    torch = _torch()
    convs = []
    for conv in net.convs:
        w = conv.weight.detach().numpy()                       # (O, C, 3, 3)
        convs.append((w.reshape(w.shape[0], -1).T.copy(), conv.bias.detach().numpy().copy()))
    hidden = None if net.hidden is None else (net.hidden.weight.detach().numpy().T.copy(),
                                              net.hidden.bias.detach().numpy().copy())
    model = TileCnn(convs, net.fc.weight.detach().numpy()[0].copy(), float(net.fc.bias.detach().numpy()[0]),
                    threshold, features=list(WIDE_FEATURES), feature_mean=np.asarray(net.feature_mean, np.float32),
                    feature_scale=np.asarray(net.feature_scale, np.float32), context=CONTEXT, hidden=hidden)
    probe_f = self_check_features(len(WIDE_FEATURES))
    with torch.no_grad():
        check = net(torch.from_numpy(self_check_input()),
                    None if probe_f is None else torch.from_numpy(probe_f)).numpy().tolist()
    return model, check


def predict(net, s: Samples, mask: np.ndarray) -> np.ndarray:
    """P(cumuliform) of the tiles where ``mask``, in order.  Whole units are run (a tile's frame context
    is its whole frame), so ``mask`` should hold whole units."""
    torch = _torch()
    data = _Batches(torch, s, net)
    prob = np.full(len(s.label), np.nan)
    units = np.unique(data.unit[mask])
    with torch.no_grad():
        for i in range(0, len(units), 256):
            logits, idx = data.logits(net, units[i:i + 256])
            prob[idx] = torch.sigmoid(logits).numpy()
    return prob[np.flatnonzero(mask)]


# ---------------------------------------------------------------- figures
def figures(s: Samples, prob: np.ndarray, mask: np.ndarray, threshold: float = 0.5,
            rule_share: float = 0.25) -> dict[str, Any]:
    """Per-domain figures over the original (copy 0) tiles where ``mask``: drone tile BA pooled and per
    video (a one-class video by the rate it has); CCSN photo AUC of the share flagged and the fixed
    rule's BA (``photos.report``, the same figures ``soarguide eval`` gives on class folders)."""
    out: dict[str, Any] = {}
    d = mask & (s.copy == 0) & (s.domain == "drone")
    if d.any():
        def rate(m, label, flagged):
            m = m & (s.label == label)
            return round(float(((prob[m] > threshold) == flagged).mean()), 4) if m.any() else None
        videos = {str(v): round(balanced_accuracy(prob[m], s.label[m], threshold), 4)
                  for v in sorted(set(s.group[d])) for m in [d & (s.group == v)]}
        worst = min(videos, key=videos.get)
        out["drone"] = {"tiles": int(d.sum()), "ba": round(balanced_accuracy(prob[d], s.label[d], threshold), 4),
                        "tpr": rate(d, 1, True), "tnr": rate(d, 0, False),
                        "videos": videos, "worst_video": {"video": worst, "ba": videos[worst]}}
    c = mask & (s.copy == 0) & (s.domain == "ccsn")
    if c.any():
        flags: dict[str, tuple[bool, list[bool]]] = {}
        for src, p, bag in zip(s.source[c], prob[c], s.bag[c]):
            flags.setdefault(src, (bag >= 0, []))[1].append(p > threshold)
        scored = [PhotoScore(Path(src), "cu" if positive else "other", float(np.mean(f)), 0.0)
                  for src, (positive, f) in flags.items()]
        rep = report(scored, ["cu"], ["other"], rule_share)
        r4 = lambda x: None if x is None else round(x, 4)  # noqa: E731
        out["ccsn"] = {"photos": len(scored), "cumuliform_photos": sum(p.cls == "cu" for p in scored),
                       "auc": r4(rep.auc_share), "rule_share": rule_share, "ba": r4(rep.ba),
                       "tpr": r4(rep.tpr), "tnr": r4(rep.tnr)}
    return out


def grouped_fold_of(s: Samples, n_folds: int) -> np.ndarray:
    """Fold index per tile: whole videos and whole CCSN groups, dealt by a digest of their name."""
    return np.array([hashlib.sha1(f"{d}:{g}".encode()).digest()[1] % n_folds for d, g in zip(s.domain, s.group)])


def cross_validate(s: Samples, n_folds: int = 4, seed: int = 0, progress=None) -> dict[str, Any]:
    """Grouped k-fold over the non-frozen data: each fold scored by a network trained on the others."""
    fold = grouped_fold_of(s, n_folds)
    prob = np.full(len(s.label), np.nan)
    usable = ~s.frozen
    for k in range(n_folds):
        test = usable & (fold == k)
        net = fit(s, usable & (fold != k), seed=seed, progress=progress)
        prob[test] = predict(net, s, test)
        if progress:
            progress(f"fold {k + 1}/{n_folds} done")
    return {"protocol": f"{n_folds}-fold grouped (whole videos, whole CCSN photo groups), frozen set excluded; "
                        "used to choose the recipe, so a selection figure",
            **figures(s, prob, usable)}


def train_and_score_frozen(s: Samples, seed: int = 0, progress=None) -> tuple[Any, dict[str, Any]]:
    """The shipped network: trained on everything but the frozen set, which it is then scored on once."""
    net = fit(s, ~s.frozen, seed=seed, progress=progress)
    prob = predict(net, s, np.ones(len(s.label), bool))
    return net, {"protocol": "frozen set (videos " + ", ".join(FROZEN_VIDEOS) + " and a fifth of the CCSN "
                             "photo groups, declared before training), scored once by the shipped model",
                 **figures(s, prob, s.frozen)}


def provenance(s: Samples, drone_root: str | None, ccsn_root: str | None) -> dict[str, Any]:
    train = ~s.frozen & (s.copy == 0)
    return {"drone_dataset": drone_root, "ccsn_dataset": ccsn_root,
            "ccsn_reference": "Zhang, Liu, Zhang, Song (2018), CloudNet, GRL 45:8665, doi:10.1029/2018GL077787",
            "videos": sorted({str(g) for g, d in zip(s.group[train], s.domain[train]) if d == "drone"}),
            "frozen_videos": list(FROZEN_VIDEOS),
            "drone_tiles": int((train & (s.domain == "drone")).sum()),
            "ccsn_photos": len({src for src, d in zip(s.source[train], s.domain[train]) if d == "ccsn"}),
            "augmented_copies": AUGMENTED_COPIES, "channels": list(CHANNELS), "epochs": EPOCHS,
            "context": CONTEXT, "hidden": HIDDEN, "units_per_step": UNITS_PER_STEP, "bag_top_k": BAG_TOP_K,
            "ccsn_bag_share": CCSN_BAG_SHARE,
            "photo_crop": PHOTO_CROP,
            "wide_features": len(WIDE_FEATURES),
            "created": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")}
