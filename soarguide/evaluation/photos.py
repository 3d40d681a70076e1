"""Photo-level evaluation on a class-folder data set (one label per photo, e.g. CCSN).

A photo has no tile labels, only its genus, so it is scored by what the detector does over its
quadrants: ``share_flagged`` (flagged / analysed quadrants, in [0, 1]) and ``max_score`` (the highest
tile score).  Given which classes are cumuliform and which are not (the rest, ambiguous genera like
Sc/Ac/Cc, are reported per class but left out of AUC and BA), the photo-level figures are

- ``auc``: area under the ROC of ``share_flagged`` (Mann-Whitney, ties count one half), cumuliform photos
  against non-cumuliform ones;
- ``ba`` of a rule fixed in advance: a photo is cumuliform when ``share_flagged >= rule_share``
  (default 0.25, three of the twelve analysed quadrants; set before any figure was looked at and never
  tuned on these photos, so the BA is a held-out figure for any model not trained on them).

Near-duplicate pairs (``near_duplicates.tsv`` in the data set: ``path_a``, ``path_b``, relative paths)
are scored once: the second photo of each pair is left out, so one photo does not count twice.

Reference for the CCSN photos: Zhang, Liu, Zhang, Song (2018), "CloudNet: Ground-based cloud
classification with deep convolutional neural network", GRL 45:8665, doi:10.1029/2018GL077787.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

DEFAULT_RULE_SHARE = 0.25
# CCSN's own README: Cu and Cb are cumuliform; Ci, Cs, As, Ns, St and Ct (contrails) are not; Sc, Ac and Cc
# (heaped elements, but small or layered) are ambiguous.  A data set can say otherwise in classes.json.
CCSN_CLASSES = {"cumuliform": ["Cu", "Cb"], "not_cumuliform": ["Ci", "Cs", "As", "Ns", "St", "Ct"]}


@dataclass
class PhotoScore:
    path: Path
    cls: str
    share_flagged: float     # flagged / analysed quadrants, 0..1
    max_score: float         # highest tile score (P(cumuliform) for the tile classifier)


@dataclass
class PhotoReport:
    per_class: dict[str, dict[str, float]]
    cumuliform: list[str]
    not_cumuliform: list[str]
    rule_share: float
    auc_share: float | None
    auc_max_score: float | None
    tpr: float | None
    tnr: float | None
    skipped_duplicates: int = 0
    photos: list[PhotoScore] = field(default_factory=list, repr=False)

    @property
    def ba(self) -> float | None:
        return None if self.tpr is None or self.tnr is None else (self.tpr + self.tnr) / 2

    def to_dict(self) -> dict:
        r = lambda x: None if x is None else round(x, 4)  # noqa: E731
        return {"protocol": "photo level: AUC of the share of quadrants flagged; BA of the fixed rule "
                            f"share_flagged >= {self.rule_share:g}",
                "classes": self.per_class, "cumuliform": self.cumuliform, "not_cumuliform": self.not_cumuliform,
                "rule_share": self.rule_share, "auc": r(self.auc_share), "auc_max_score": r(self.auc_max_score),
                "tpr": r(self.tpr), "tnr": r(self.tnr), "ba": r(self.ba),
                "near_duplicates_skipped": self.skipped_duplicates}


def class_roles(root: Path, cumuliform: list[str] | None, not_cumuliform: list[str] | None,
                present: list[str]) -> tuple[list[str], list[str]]:
    """(cumuliform, not cumuliform) classes among ``present``.

    From the flags; without them from the data set's ``classes.json`` (``{"cumuliform": [...],
    "not_cumuliform": [...]}``), else CCSN's roles.  Given only the cumuliform classes, every other class
    counts as not cumuliform.
    """
    if cumuliform is None and not_cumuliform is None and (root / "classes.json").is_file():
        doc = json.loads((root / "classes.json").read_text())
        cumuliform, not_cumuliform = list(doc.get("cumuliform", [])), list(doc.get("not_cumuliform", []))
    if cumuliform is None:
        cumuliform = CCSN_CLASSES["cumuliform"]
        not_cumuliform = not_cumuliform if not_cumuliform is not None else CCSN_CLASSES["not_cumuliform"]
    elif not_cumuliform is None:
        not_cumuliform = [c for c in present if c not in cumuliform]
    return [c for c in cumuliform if c in present], [c for c in not_cumuliform if c in present]


def near_duplicates_to_skip(root: Path) -> set[Path]:
    """The second photo of each listed near-duplicate pair (so each pair is scored once)."""
    tsv = root / "near_duplicates.tsv"
    if not tsv.is_file():
        return set()
    with tsv.open(newline="") as fh:
        return {root / row["path_b"] for row in csv.DictReader(fh, delimiter="\t") if row.get("path_b")}


def auc(positives: np.ndarray, negatives: np.ndarray) -> float | None:
    """P(score of a random positive > a random negative), ties one half; None when a side is empty."""
    pos, neg = np.asarray(positives, float), np.asarray(negatives, float)
    if pos.size == 0 or neg.size == 0:
        return None
    allv = np.concatenate([pos, neg])
    order = allv.argsort(kind="mergesort")
    ranks = np.empty(allv.size)
    sorted_v = allv[order]
    # average ranks over ties
    i = 0
    while i < allv.size:
        j = i
        while j + 1 < allv.size and sorted_v[j + 1] == sorted_v[i]:
            j += 1
        ranks[order[i:j + 1]] = (i + j) / 2 + 1
        i = j + 1
    return float((ranks[:pos.size].sum() - pos.size * (pos.size + 1) / 2) / (pos.size * neg.size))


def report(photos: list[PhotoScore], cumuliform: list[str], not_cumuliform: list[str],
           rule_share: float = DEFAULT_RULE_SHARE, skipped_duplicates: int = 0) -> PhotoReport:
    per_class: dict[str, dict[str, float]] = {}
    for cls in sorted({p.cls for p in photos}):
        shares = np.array([p.share_flagged for p in photos if p.cls == cls])
        role = "cumuliform" if cls in cumuliform else "not cumuliform" if cls in not_cumuliform else "ambiguous"
        per_class[cls] = {"role": role, "photos": int(shares.size),
                          "mean_share_flagged": round(float(shares.mean()), 4),
                          "photos_flagged_by_rule": round(float((shares >= rule_share).mean()), 4)}
    pos = [p for p in photos if p.cls in cumuliform]
    neg = [p for p in photos if p.cls in not_cumuliform]
    pos_share = np.array([p.share_flagged for p in pos])
    neg_share = np.array([p.share_flagged for p in neg])
    return PhotoReport(
        per_class, cumuliform, not_cumuliform, rule_share,
        auc(pos_share, neg_share), auc(np.array([p.max_score for p in pos]), np.array([p.max_score for p in neg])),
        float((pos_share >= rule_share).mean()) if pos else None,
        float((neg_share < rule_share).mean()) if neg else None, skipped_duplicates, photos)


def write_photo_plots(out: Path, rep: PhotoReport) -> list[Path]:
    """``photo_classes.png`` (mean share flagged per class, coloured by role) and ``photo_roc.png``."""
    from soarguide.plotting import finish, pyplot
    plt = pyplot()
    out.mkdir(parents=True, exist_ok=True)
    colours = {"cumuliform": "tab:green", "not cumuliform": "tab:red", "ambiguous": "tab:grey"}
    fig, ax = plt.subplots(figsize=(7, 3.6))
    names = list(rep.per_class)
    for i, name in enumerate(names):
        c = rep.per_class[name]
        ax.bar(i, c["mean_share_flagged"], color=colours[c["role"]])
    for role, colour in colours.items():      # zero-height bars: legend entries in the roles' colours
        ax.bar([0], [0], color=colour, label=role)
    ax.axhline(rep.rule_share, color="black", lw=0.8, ls="--", label=f"rule share {rep.rule_share:g}")
    ax.set_xticks(range(len(names)), names)
    paths = [finish(fig, ax, out / "photo_classes.png", "class", "mean share of quadrants flagged",
                    "Quadrants flagged per photo, by class")]
    pos = np.array([p.share_flagged for p in rep.photos if p.cls in rep.cumuliform])
    neg = np.array([p.share_flagged for p in rep.photos if p.cls in rep.not_cumuliform])
    if pos.size and neg.size:
        thresholds = np.unique(np.concatenate([pos, neg, [np.inf]]))[::-1]
        tpr = [(pos >= t).mean() for t in thresholds] + [1.0]
        fpr = [(neg >= t).mean() for t in thresholds] + [1.0]
        fig, ax = plt.subplots(figsize=(4.5, 4.2))
        ax.plot(fpr, tpr, label=f"share flagged (AUC {rep.auc_share:.3f})")
        ax.plot([0, 1], [0, 1], color="grey", lw=0.6)
        ax.scatter([1 - rep.tnr], [rep.tpr], color="black", zorder=3, label=f"rule (BA {rep.ba:.3f})")
        paths.append(finish(fig, ax, out / "photo_roc.png", "false positive rate (non-cumuliform photos)",
                            "true positive rate (cumuliform photos)", "Photo-level ROC", "lower right"))
    return paths
