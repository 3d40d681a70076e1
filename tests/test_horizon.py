"""The true horizon from the attitude: in a banked turn the ground tilts into the frame's lower tiles, and
the grid's level-flight rule ("the bottom row is ground") no longer holds.  The sky map keeps tiles mostly
below the horizon out, whatever the detector made of them."""

import numpy as np
import pytest

from soarguide.camera import CameraModel
from soarguide.detector import create_detector
from soarguide.pose import Pose
from soarguide.settings import CameraSettings, Settings, SkyMapSettings
from soarguide.skymap import Observation, SkyMap
from soarguide.sim.camera import SimCamera
from soarguide.sim.world import World


def test_the_share_below_the_horizon_tilts_with_roll():
    m = CameraModel(CameraSettings())
    level = m.below_horizon_share(4, 4, 2.0, 0.0, 2.0)
    assert (level[:3] == 0).all()                                  # wings level: only the bottom row
    right = m.below_horizon_share(4, 4, 2.0, 45.0, 2.0)
    left = m.below_horizon_share(4, 4, 2.0, -45.0, 2.0)
    assert right[2, 3] == 1.0 and right[2, 0] == 0.0               # right wing down: ground on the right
    assert np.allclose(left, right[:, ::-1])                       # and the mirror image to the left


def test_ground_tiles_of_a_banked_frame_never_enter_the_sky_map():
    sky = SkyMap(SkyMapSettings(), CameraModel(CameraSettings()))
    score = np.full((4, 4), 30.0)                                 # every tile "cumuliform", ground included
    analysed = np.ones((4, 4), bool)
    sky.add_with_pose(Observation(0.0, score, analysed), Pose(0.0, 0.0, pitch_deg=2.0, roll_deg=45.0))
    share = CameraModel(CameraSettings()).below_horizon_share(4, 4, 2.0, 45.0, 2.0)
    kept_out = share > SkyMapSettings().max_below_horizon
    assert sky.tiles_below_horizon == int(kept_out.sum()) > 0 and not kept_out[0, :3].any()


@pytest.mark.parametrize("roll", [-45.0, -30.0, -15.0, 15.0, 30.0, 45.0])
def test_a_cloud_free_banked_sky_puts_no_evidence_in_the_sky_map(roll):
    """A clear sky over the tilted ground edge, rendered as the simulated camera does, through the default
    detector: nothing in the sky map reaches the ranking's evidence floor (before, the two tiles holding
    the tilted ground edge read p 1.00 and the 9 deg ring filled with false evidence)."""
    settings = Settings()
    camera = SimCamera(World((0.0, 10000.0), 1000.0))             # no cloud at all
    detector = create_detector(settings.detector, smoothing=False)
    sky = SkyMap(settings.skymap, CameraModel(settings.camera))
    for k, heading in enumerate(range(0, 360, 30)):
        img = camera.render(0.0, 0.0, 300.0, float(heading), pitch_deg=2.0, roll_deg=roll, frame_seed=k)
        r = detector.detect(img)
        sky.add_with_pose(Observation(float(k), r.evidence, ~r.excluded),
                          Pose(float(k), float(heading), pitch_deg=2.0, roll_deg=roll))
    assert sky.evidence.max() < settings.ranking.min_evidence, sky.evidence.max()


# ---------------------------------------------------------------- the detectors see only the sky
from soarguide.detector.horizon import Horizon  # noqa: E402
from soarguide.settings import DetectorSettings, build, to_dict  # noqa: E402
from soarguide.sim.world import Cloud  # noqa: E402

DETECTORS = ("canny_hough", "tile_classifier", "tile_cnn", "pretrained")


def _detector(method: str):
    d = to_dict(Settings().detector)
    d["method"] = method
    det = create_detector(build(DetectorSettings, d), smoothing=False)
    assert det.name == method, getattr(det, "fallback_reason", "")
    return det


@pytest.mark.parametrize("method", DETECTORS)
@pytest.mark.parametrize("roll", [-45.0, -30.0, -15.0, 15.0, 30.0, 45.0])
def test_a_cloud_free_banked_sky_gives_no_detection_with_the_pose(method, roll):
    """Every detector, given the camera's horizon at capture time, flags nothing in a clear banked sky (the
    tile classifier flagged up to 4 tiles of the tilted ground edge without it) and leaves the tiles that
    are mostly ground out of the analysis."""
    camera = SimCamera(World((0.0, 10000.0), 1000.0))
    model = CameraModel(Settings().camera)
    det = _detector(method)
    for k, heading in enumerate((0.0, 90.0, 200.0)):
        img = camera.render(0.0, 0.0, 300.0, heading, pitch_deg=2.0, roll_deg=roll, frame_seed=k)
        r = det.detect(img, Horizon(model, 2.0, roll, 2.0))
        assert not r.cumuliform.any(), (heading, np.argwhere(r.cumuliform).tolist())
        share = model.below_horizon_share(4, 4, 2.0, roll, -2.0)      # below 2 deg above the horizon
        assert r.excluded[share > 0.5].all()


@pytest.mark.parametrize("method", DETECTORS)
@pytest.mark.parametrize("roll", [-30.0, 30.0])
def test_a_cloud_above_a_tilted_horizon_is_still_found(method, roll):
    world = World((0.0, 10000.0), 1000.0)
    world.clouds.append(Cloud(0.0, 1800.0, 1.0))                  # dead ahead, about 22 deg up
    img = SimCamera(world).render(0.0, 0.0, 300.0, 0.0, pitch_deg=2.0, roll_deg=roll, frame_seed=1)
    r = _detector(method).detect(img, Horizon(CameraModel(Settings().camera), 2.0, roll, 2.0))
    assert r.cumuliform[:2].sum() >= 2, np.argwhere(r.cumuliform).tolist()


def test_the_horizon_mask_follows_the_camera_model():
    model = CameraModel(Settings().camera)
    level = Horizon(model, 0.0, 0.0, 2.0).sky_mask(1024, 576)
    rows = np.flatnonzero(~level[:, 512])
    # Level flight with the mount's 12 deg up-tilt: the horizon lies below the image centre.
    assert 288 < rows[0] < 576 and level[:rows[0], 512].all() and not level[rows[0]:, 512].any()
    banked = Horizon(model, 0.0, 30.0, 2.0).sky_mask(1024, 576)
    ground_rows = (~banked).sum(axis=0)
    assert ground_rows[900] > ground_rows[512] > ground_rows[100]  # right wing down: ground higher on the right
