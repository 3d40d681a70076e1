"""The data split of the pretrained-backbone detector (issue #25), declared before its first run.

Declared 2026-12-20, before any feature of the pretrained backbone was computed on these data sets:

- **frozen drone videos**: ``DJI_0040`` and ``DJI_0277``, the same two as the tile CNN's
  (``cnn_train.FROZEN_VIDEOS``).  No shipped model has trained on them; three earlier recipes were scored
  on them once each (docs/evaluation.md), none of them this detector.  Eleven labelled videos leave no
  fresh pair that is not a training video of an earlier recipe, and those two are the ones that never
  were.
- **frozen CCSN groups**: a fresh fifth, by a digest of the group's name with a salt of this issue, so it
  shares about a fifth of its groups with the old frozen fifth by chance and no more.  The old frozen
  fifth has been looked at three times; the groups of it outside the new fifth become ordinary training
  and selection data.

Every choice (backbone stage, pooling, head, context, calibration, threshold) is made on grouped folds of
the rest (whole videos, whole near-duplicate groups); the frozen set is scored once per shipped recipe,
and each look is recorded in docs/evaluation.md.
"""

from __future__ import annotations

import hashlib

FROZEN_VIDEOS = ("DJI_0040", "DJI_0277")
SALT = "issue-25-frozen:"


def frozen_ccsn_group(group: str) -> bool:
    """True for the CCSN photo groups of this detector's frozen set (a fifth, by a salted digest)."""
    return hashlib.sha1((SALT + group).encode()).digest()[0] % 5 == 0


def frozen_video(video: str) -> bool:
    return video in FROZEN_VIDEOS
