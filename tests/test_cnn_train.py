"""Training the tile CNN (PyTorch, the cnn extra): samples from both domains, MIL bags, export to numpy."""

import importlib.util
import json

import cv2
import numpy as np
import pytest

from soarguide.cli import main
from soarguide.detector.tile_cnn import TileCnn
from soarguide.evaluation import cnn_train
from soarguide.evaluation.datasets import LabelGrid, load_tile_dataset
from soarguide.settings import load_settings
from soarguide.sim.render import sample_scenes
from synthetic_dataset import make_tile_dataset

HAVE_TORCH = importlib.util.find_spec("torch") is not None


def _ccsn(tmp_path):
    scenes = sample_scenes()
    root = tmp_path / "ccsn"
    for cls, name in (("Cu", "cumulus"), ("Ci", "veil"), ("St", "clear"), ("Sc", "cumulus")):
        (root / cls).mkdir(parents=True)
        for k in range(2):
            cv2.imwrite(str(root / cls / f"{cls}-{k}.jpg"), cv2.flip(scenes[name], 1) if k else scenes[name])
    (root / "near_duplicates.tsv").write_text("path_a\tpath_b\tdhash256_distance\nCu/Cu-0.jpg\tCi/Ci-1.jpg\t3\n")
    return root


def test_samples_cover_both_domains_with_bags_and_groups(tmp_path):
    ds = load_tile_dataset(make_tile_dataset(tmp_path / "drone"), LabelGrid(4, 4, 1))
    root = _ccsn(tmp_path)
    s = cnn_train.build_samples(ds, root, load_settings().detector, copies=1)
    assert s.x.shape[1:] == (24, 40, 3) and len(s.f) == len(s.x)
    drone = s.domain == "drone"
    assert drone.sum() == 2 * 144 and set(s.label[drone]) <= {0, 1}
    cu = (s.domain == "ccsn") & (s.bag >= 0)
    assert len(np.unique(s.bag[cu])) == 4 and (s.label[cu] == -1).all()     # 2 Cu photos x 2 copies, bags
    assert ((s.domain == "ccsn") & (s.label == 0)).sum() == 4 * 2 * 12      # Ci + St photos x 2 copies, all negative
    assert not any("/Sc/" in src for src in s.source)                         # ambiguous genus left out
    groups = cnn_train.ccsn_groups(root, sorted(root.glob("*/*.jpg")))
    assert groups[root / "Ci" / "Ci-1.jpg"] == groups[root / "Cu" / "Cu-0.jpg"]   # a near-duplicate pair


@pytest.mark.skipif(not HAVE_TORCH, reason="PyTorch (the cnn extra) is not installed")
def test_a_trained_network_exports_to_numpy_exactly(tmp_path, monkeypatch):
    monkeypatch.setattr(cnn_train, "CHANNELS", (4, 4, 4))
    ds = load_tile_dataset(make_tile_dataset(tmp_path / "drone"), LabelGrid(4, 4, 1))
    s = cnn_train.build_samples(ds, _ccsn(tmp_path), load_settings().detector, copies=1)
    net = cnn_train.fit(s, np.ones(len(s.label), bool), epochs=2)
    model, check = cnn_train.export(net)
    again = TileCnn.from_doc(json.loads(json.dumps(model.to_doc(check))))      # passes its self-check
    assert again.context == cnn_train.CONTEXT
    mask = s.copy == 0
    unit = cnn_train.unit_ids(s)
    # The detector runs one frame at a time, which is what a context model's mean is taken over.
    numpy_prob = np.concatenate([again.probability(s.x[m].astype(np.float32), again.standardise(s.f[m].astype(np.float64)))
                                 for u in np.unique(unit[mask]) for m in [mask & (unit == u)]])
    np.testing.assert_allclose(numpy_prob, cnn_train.predict(net, s, mask), atol=1e-4)


def test_units_are_whole_frames_and_photos(tmp_path):
    ds = load_tile_dataset(make_tile_dataset(tmp_path / "drone"), LabelGrid(4, 4, 1))
    s = cnn_train.build_samples(ds, _ccsn(tmp_path), load_settings().detector, copies=1)
    unit = cnn_train.unit_ids(s)
    sizes = np.bincount(unit)
    assert set(sizes) == {12}                     # 3 analysed rows x 4 columns, every frame and photo
    for u in range(unit.max() + 1):
        m = unit == u
        assert len(set(s.source[m])) == 1 and len(set(s.copy[m])) == 1


def test_without_pytorch_train_cnn_says_what_to_install(tmp_path, capsys, monkeypatch):
    from soarguide.evaluation.train import TrainingUnavailable

    def missing():
        raise TrainingUnavailable("training the CNN needs PyTorch: pip install 'soarguide[cnn]'")
    if HAVE_TORCH:                 # where it is installed, make it look absent
        monkeypatch.setattr(cnn_train, "_torch", missing)
    data = make_tile_dataset(tmp_path / "drone")
    assert main(["train", str(data), "--model", "cnn", "--out", str(tmp_path / "m.json")]) == 2
    assert "soarguide[cnn]" in capsys.readouterr().err and not (tmp_path / "m.json").exists()


def test_figures_per_domain():
    """Drone BA per video (a one-class video by the rate it has); CCSN photos by their share of flagged tiles."""
    n = 8
    s = cnn_train.Samples(
        x=np.zeros((n, 24, 40, 3), np.float16), f=np.zeros((n, 1), np.float32),
        label=np.array([1, 0, 1, 1, 0, 0, -1, -1]), weight=np.ones(n, np.float32),
        bag=np.array([-1, -1, -1, -1, -1, -1, 0, 0]),
        domain=np.array(["drone"] * 4 + ["ccsn"] * 4, dtype=object),
        group=np.array(["A", "A", "B", "B", "g1", "g1", "g2", "g2"], dtype=object),
        copy=np.zeros(n, np.int16), frozen=np.zeros(n, bool),
        source=np.array(["a", "a", "b", "b", "neg.jpg", "neg.jpg", "pos.jpg", "pos.jpg"], dtype=object))
    prob = np.array([0.9, 0.8, 0.9, 0.2, 0.1, 0.1, 0.9, 0.1])
    out = cnn_train.figures(s, prob, np.ones(n, bool))
    assert out["drone"]["videos"] == {"A": 0.5, "B": 0.5}           # B has positives only: its TPR
    assert out["drone"]["tpr"] == pytest.approx(2 / 3, abs=1e-4) and out["drone"]["tnr"] == 0.0
    assert out["ccsn"]["photos"] == 2 and out["ccsn"]["auc"] == 1.0 and out["ccsn"]["ba"] == 1.0


@pytest.mark.skipif(not HAVE_TORCH, reason="PyTorch (the cnn extra) is not installed")
def test_a_cumulus_photo_counts_by_its_three_most_cumuliform_tiles(monkeypatch):
    import torch
    logits = torch.tensor([4.0, -3.0, 1.0, 2.0, -5.0, -2.0])
    assert float(cnn_train.bag_logit_of(logits)) == pytest.approx((4 + 2 + 1) / 3)
    monkeypatch.setattr(cnn_train, "BAG_TOP_K", 0)                  # the soft maximum: near the highest tile
    assert 3.5 < float(cnn_train.bag_logit_of(logits)) < 4.0
