"""Typed, validated settings loaded from TOML.

Every tunable of soarguide lives in one dataclass tree whose defaults are the
paper's values (Tables 2 to 4), except ``detector.method``: the default
detector is the learned tile classifier, which won leave-one-video-out
(docs/evaluation.md); ``config/paper.toml`` selects the paper's method.  Each field carries its unit, a one-line meaning and its valid
range in ``field(metadata=...)`` so validation errors can name the key and the
rule, and ``config/default.toml`` can be checked against the code.

Loading order: dataclass defaults, then ``--config FILE`` (a partial file is
fine), then every ``--set section.key=value`` override.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, get_type_hints


class ConfigError(ValueError):
    """A configuration value is missing, unknown, mistyped or out of range."""


def param(default: Any, unit: str, help: str, *, min: float | None = None,
          max: float | None = None, choices: tuple[str, ...] | None = None,
          min_exclusive: bool = False, required: bool = False) -> Any:
    """A settings field with its unit, meaning and valid range (``required``: no default in files)."""
    return field(default=default, metadata={
        "unit": unit, "help": help, "min": min, "max": max,
        "choices": choices, "min_exclusive": min_exclusive, "required": required})


# --------------------------------------------------------------------------
# Detector (paper section 4, Tables 2 to 4)
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class FrameSettings:
    width: int = param(1024, "px", "resize width; height keeps the aspect ratio (paper Eq. 1)", min=64, max=8192)
    pad_to_aspect: float = param(
        16 / 9, "width/height",
        "frames wider than this are taken as the upper part of a frame of this aspect and padded at the "
        "bottom (e.g. 1024x432 crops of 1024x576 frames); 0 disables", min=0.0, max=10.0)


@dataclass(frozen=True)
class PreprocessSettings:
    clahe_clip: float = param(0.0, "-", "CLAHE contrast normalisation of lightness before Canny (0: off, the paper)",
                              min=0.0, max=40.0)
    clahe_tiles: int = param(8, "cells", "CLAHE grid size across the frame width", min=1, max=64)
    colour_mode: str = param("fixed", "-", "'fixed': the paper's R, G, B > min_channel; 'frame': min_channel is "
                             "taken relative to the frame (min_channel x frame median gray / 128)",
                             choices=("fixed", "frame"))


@dataclass(frozen=True)
class CannySettings:
    lower: float = param(150.0, "gradient", "hysteresis lower threshold (paper Table 2)", min=0.0, max=10000.0)
    upper: float = param(300.0, "gradient", "hysteresis upper threshold (paper Table 2)", min=0.0, max=10000.0)
    aperture: int = param(3, "px", "Sobel aperture size (3, 5 or 7)", min=3, max=7)
    l2_gradient: bool = param(False, "-", "use the L2 gradient norm instead of L1")
    adaptive_percentile: float = param(0.0, "%", "per-frame thresholds: 'upper' becomes this percentile of the "
                                       "frame's gray gradient magnitude and 'lower' keeps its ratio to it "
                                       "(0: fixed thresholds, the paper)", min=0.0, max=99.99)


@dataclass(frozen=True)
class CircleSettings:
    enabled: bool = param(True, "-", "count circles from HoughCircles")
    dp: float = param(7.0, "ratio", "inverse accumulator resolution (paper Table 3)", min=1.0, max=32.0)
    min_dist: float = param(12.0, "px", "minimum distance between circle centres", min=1.0, max=4096.0)
    param1: float = param(10.0, "gradient", "HOUGH_GRADIENT upper Canny threshold", min=1.0, max=10000.0)
    param2: float = param(20.0, "votes", "HOUGH_GRADIENT accumulator threshold", min=1.0, max=10000.0)
    min_radius: int = param(5, "px", "minimum circle radius", min=0, max=4096)
    max_radius: int = param(20, "px", "maximum circle radius", min=1, max=4096)


@dataclass(frozen=True)
class LineSettings:
    enabled: bool = param(True, "-", "count lines from HoughLinesP")
    rho: float = param(100.0, "px", "distance resolution of the accumulator (paper Table 4)", min=0.1, max=4096.0)
    theta_deg: float = param(90.0, "deg", "angle resolution of the accumulator (pi/2 in the paper)", min=0.01, max=180.0)
    threshold: int = param(10, "votes", "accumulator threshold", min=1, max=100000)
    min_line_length: float = param(10.0, "px", "minimum line length", min=0.0, max=8192.0)
    max_line_gap: float = param(15.0, "px", "maximum gap between points of one line", min=0.0, max=8192.0)


@dataclass(frozen=True)
class GridSettings:
    rows: int = param(4, "cells", "grid rows over the (padded) frame", min=1, max=64)
    cols: int = param(4, "cells", "grid columns", min=1, max=64)
    excluded_bottom_rows: int = param(1, "cells", "bottom rows ignored as horizon and ground", min=0, max=63)


@dataclass(frozen=True)
class ColourSettings:
    enabled: bool = param(True, "-", "reject primitives whose sample pixel is not cloud-coloured")
    min_channel: float = param(120.0, "0-255", "R, G and B must all exceed this (paper section 4)", min=0.0, max=255.0)
    min_red_blue_ratio: float = param(0.6, "ratio", "R/B must exceed this (Long et al.)", min=0.0, max=10.0)
    sample: str = param("centre", "-",
                        "which pixel of a primitive is tested: 'centre' (line midpoint, circle centre), "
                        "'first_point' (the original code: first line end, circle centre) or "
                        "'patch' (median of a 5x5 patch around the centre)",
                        choices=("centre", "first_point", "patch"))


@dataclass(frozen=True)
class SmoothingSettings:
    enabled: bool = param(True, "-", "Kalman-smooth counts per quadrant across video frames")
    process_noise_var: float = param(0.1, "count^2", "white-noise variance of the constant-velocity model", min=0.0, max=1e6)
    dt: float = param(0.1, "step", "time step of the process model (the original code's 0.1)", min=1e-6, max=1e3)
    measurement_var: float = param(5.0, "count^2", "variance of one frame's count", min=1e-9, max=1e9)
    initial_count: float = param(2.0, "count", "initial state estimate", min=0.0, max=1e6)
    initial_var: float = param(1000.0, "count^2", "initial state variance", min=1e-9, max=1e12)


@dataclass(frozen=True)
class DecisionSettings:
    threshold: float = param(7.0, "primitives", "a quadrant is cumuliform when lines + circles exceed this", min=0.0, max=1e6)
    line_weight: float = param(1.0, "-", "weight of the line count in the score", min=0.0, max=100.0)
    circle_weight: float = param(1.0, "-", "weight of the circle count in the score", min=0.0, max=100.0)


@dataclass(frozen=True)
class ClassifierSettings:
    model: str = param("tile-classifier-drone-sky", "name or path",
                       "tile-classifier model: a name in config/models/ (without .json) or a file path (relative "
                       "paths: the working directory, then the soarguide install); made by 'soarguide train'")
    probability_threshold: float = param(0.0, "probability", "a tile is cumuliform above this probability "
                                         "(0: the threshold stored in the model)", min=0.0, max=0.999)
    cnn_model: str = param("tile-cnn-drone-ccsn", "name or path",
                           "tile CNN model (detector.method = 'tile_cnn'): a name in config/models/ or a file path; "
                           "made by 'soarguide train --model cnn'")
    pretrained_model: str = param("pretrained-lite0", "name or path",
                                  "pretrained-feature detector's head (detector.method = 'pretrained'): a name in "
                                  "config/models/ or a file path, its ONNX backbone beside it; made by "
                                  "'soarguide train --model pretrained'")


@dataclass(frozen=True)
class DetectorSettings:
    method: str = param("tile_classifier", "-", "detector plugin: 'tile_classifier' (the default: learned, on "
                        "cloud-sky boundary and colour features, leave-one-video-out BA 0.907 against 0.741 for "
                        "the paper's; falls back to 'canny_hough' when its model cannot be used) or "
                        "'canny_hough' (the paper's method alone)",
                        choices=("canny_hough", "tile_classifier", "tile_cnn", "pretrained"))
    frame: FrameSettings = field(default_factory=FrameSettings)
    preprocess: PreprocessSettings = field(default_factory=PreprocessSettings)
    canny: CannySettings = field(default_factory=CannySettings)
    circles: CircleSettings = field(default_factory=CircleSettings)
    lines: LineSettings = field(default_factory=LineSettings)
    grid: GridSettings = field(default_factory=GridSettings)
    colour: ColourSettings = field(default_factory=ColourSettings)
    smoothing: SmoothingSettings = field(default_factory=SmoothingSettings)
    decision: DecisionSettings = field(default_factory=DecisionSettings)
    classifier: ClassifierSettings = field(default_factory=ClassifierSettings)

    def check(self) -> None:
        if self.canny.lower > self.canny.upper:
            raise ConfigError("detector.canny.lower: must not exceed detector.canny.upper")
        if self.canny.aperture not in (3, 5, 7):
            raise ConfigError("detector.canny.aperture: must be 3, 5 or 7")
        if self.circles.min_radius > self.circles.max_radius:
            raise ConfigError("detector.circles.min_radius: must not exceed detector.circles.max_radius")
        if self.grid.excluded_bottom_rows >= self.grid.rows:
            raise ConfigError("detector.grid.excluded_bottom_rows: must be less than detector.grid.rows")


# --------------------------------------------------------------------------
# Camera, sky map, ranking (paper section 6.1)
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class CameraSettings:
    hfov_deg: float = param(60.0, "deg", "horizontal field of view (the paper's camera sees +-30 deg)", min=1.0, max=179.0)
    vfov_deg: float = param(0.0, "deg", "vertical field of view; 0 derives it from hfov and the aspect ratio", min=0.0, max=179.0)
    mount_yaw_deg: float = param(0.0, "deg", "camera yaw relative to the nose, positive to the right", min=-180.0, max=180.0)
    mount_pitch_deg: float = param(
        12.0, "deg", "camera pitch relative to the airframe, positive up; 12 puts the level horizon inside the "
        "bottom quarter (60 deg HFOV, 16:9), where the paper's method expects it, with margin for the glide's "
        "nose-down pitch (9.2 would put it exactly on the quarter line)", min=-90.0, max=90.0)
    width_px: int = param(1024, "px", "image width the detector grid refers to", min=16, max=16384)
    height_px: int = param(576, "px", "image height the detector grid refers to", min=16, max=16384)


@dataclass(frozen=True)
class SkyMapSettings:
    azimuth_bin_deg: float = param(5.0, "deg", "width of one azimuth bin", min=0.5, max=90.0)
    elevation_bands_deg: tuple[float, ...] = param(
        (0.0, 6.0, 12.0, 20.0, 35.0, 90.0), "deg", "edges of the elevation bands, ascending")
    half_life_s: float = param(180.0, "s", "evidence halves after this long without a new sighting", min=1.0, max=1e6)
    coverage_window_s: float = param(120.0, "s", "a bin counts as covered when seen within this window", min=1.0, max=1e6)
    max_pose_age_s: float = param(0.5, "s", "frames farther than this from any pose sample are dropped", min=0.0, max=60.0)
    horizon_margin_deg: float = param(2.0, "deg", "a tile's point counts as below the true horizon (from the pose's "
                                      "pitch and roll) when it is this far below it: the attitude's error", min=0.0, max=20.0)
    max_below_horizon: float = param(0.1, "-", "a tile with more than this share of its area below the true horizon "
                                     "never enters the sky map: a banked turn tilts the ground into the frame's lower "
                                     "tiles, and the detectors judge a whole tile, so a tilted ground edge through "
                                     "one reads as a cloud edge (judging its sky part only is not built yet)",
                                     min=0.0, max=1.0)

    def check(self) -> None:
        bands = self.elevation_bands_deg
        if len(bands) < 2 or any(bands[i + 1] <= bands[i] for i in range(len(bands) - 1)):
            raise ConfigError("skymap.elevation_bands_deg: needs at least two strictly ascending edges")
        if bands[0] < -90 or bands[-1] > 90:
            raise ConfigError("skymap.elevation_bands_deg: edges must lie within [-90, 90]")
        if abs(360.0 / self.azimuth_bin_deg - round(360.0 / self.azimuth_bin_deg)) > 1e-9:
            raise ConfigError("skymap.azimuth_bin_deg: must divide 360 evenly")


@dataclass(frozen=True)
class TrackSettings:
    """Cloud tracks (``soarguide.cloud_tracks``): each cumulus as a ground position with its covariance."""

    tile_evidence: float = param(7.0, "primitives", "a tile with at least this evidence belongs to a cloud sighting "
                                 "(the detection threshold in the sky map's unit)", min=0.0, max=1e6)
    base_sigma_share: float = param(0.1, "-", "prior error of the configured cloud base, as a share of its height "
                                    "above the aircraft's start", min=0.0, max=1.0, min_exclusive=True)
    position_walk_mps: float = param(1.5, "m/s", "random walk of a cloud's position beyond its modelled drift "
                                     "(growth to one side, the wind estimate's error): sigma grows by this x sqrt(t s)",
                                     min=0.0, max=50.0)
    gate: float = param(9.21, "-", "a sighting joins a track when its squared Mahalanobis distance is below this "
                        "(chi-square, 2 degrees of freedom, 99 %)", min=0.1, max=1000.0)
    error_correlation_s: float = param(10.0, "s", "a sighting's error is taken as independent of the track's "
                                       "previous one only after this long: one tile's quantisation repeats frame "
                                       "after frame from nearly the same place, so sightings closer together than "
                                       "this count as a share of one (their error variance scaled up)",
                                       min=0.0, max=600.0)
    min_hits: int = param(2, "-", "sightings before a track is a candidate", min=1, max=1000)
    max_misses: int = param(8, "-", "frames in a row that had the track in view without seeing it before it dies",
                            min=1, max=100000)
    max_age_s: float = param(600.0, "s", "a track not seen for this long dies", min=1.0, max=1e6)
    max_tracks: int = param(60, "-", "tracks kept (the weakest die first)", min=1, max=10000)
    min_bearing_sigma_deg: float = param(0.5, "deg", "floor of a sighting's bearing error (the pose's heading "
                                         "error)", min=0.01, max=45.0)
    lean: str = param("plume", "-", "where a cloud's lift is at the aircraft's height: 'plume' (a fixed ground "
                      "source, the column leaning downwind at wind / rise, the cloud still while it lives; ArduPilot "
                      "SITL's thermal model) or 'drift' (the thermal and its cloud drift with the wind together, "
                      "lift straight under the cloud); soaring-reference.md says which source backs each",
                      choices=("plume", "drift"))


@dataclass(frozen=True)
class RankingSettings:
    cloud_base_agl_m: float = param(1200.0, "m", "cloud base height above the ground, for distance from elevation", min=10.0, max=10000.0)
    min_elevation_deg: float = param(2.0, "deg", "below this the distance cannot be told; the fallback distance is used", min=0.1, max=45.0)
    fallback_distance_m: float = param(6000.0, "m", "distance assumed when the elevation is too low to tell", min=100.0, max=1e6)
    glide_ratio: float = param(13.6 / 0.367, "-", "distance per height lost (paper: 13.6 m/s at 0.367 m/s sink)", min=1.0, max=200.0)
    safety_margin: float = param(0.8, "-", "share of the still-air glide range that may be used", min=0.05, max=1.0)
    cruise_speed_mps: float = param(13.6, "m/s", "airspeed at which the glide ratio holds (AIRSPEED_CRUISE or "
                                    "FW_AIRSPD_TRIM; paper: 13.6 m/s), for the ground speed a wind leaves along a "
                                    "bearing", min=1.0, max=100.0)
    alt_min_m: float = param(100.0, "m", "safe floor above the ground (SOAR_ALT_MIN)", min=0.0, max=10000.0)
    min_reach_probability: float = param(0.8, "-", "a cloud is a target only when at least this share of the "
                                         "distances its base's elevation span allows lies within the glide "
                                         "range (the risk of arriving too low)", min=0.0, max=1.0)
    min_evidence: float = param(7.0, "primitives", "candidates below this evidence are ignored (the paper's count "
                                "threshold; the tile classifier's probability threshold reads as 7)",
                                min=0.0, max=1e6)
    elevation_weight: float = param(1.0, "-", "score bonus per unit of normalised elevation (higher = nearer)", min=0.0, max=100.0)
    distance_weight: float = param(0.5, "-", "score penalty per unit of distance/range", min=0.0, max=100.0)
    destination_weight: float = param(0.3, "-", "score bonus for candidates toward the mission destination", min=0.0, max=100.0)
    hysteresis_margin: float = param(0.2, "-", "a new target must beat the current one by this share of its score", min=0.0, max=10.0)
    max_candidates: int = param(8, "-", "candidates returned", min=1, max=360)
    max_target_sigma_m: float = param(250.0, "m", "a cloud track becomes a target only when its position is known "
                                      "this well (1-sigma, the error ellipse's major axis): until then the aircraft "
                                      "flies on and every frame sharpens it", min=1.0, max=1e5)
    source: str = param("tracks", "-", "what candidates come from: 'tracks' (cloud tracks with positions and "
                        "covariances, the default; docs/skymap.md, 'Cloud tracks') or 'grid' (the sky map's "
                        "azimuth bins, ranged from their elevation band: the paper's sky map, and the policy "
                        "before cloud tracks)", choices=("grid", "tracks"))


# --------------------------------------------------------------------------
# Vehicle, guidance, app, dashboard
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class VehicleSettings:
    url: str = param("udpin://0.0.0.0:14540", "-",
                     "MAVSDK connection URL: udpin://0.0.0.0:14540 (PX4 SITL), udpin://0.0.0.0:14550 "
                     "(ArduPilot SITL), serial:///dev/ttyAMA0:921600 (a real link)")
    connect_timeout_s: float = param(15.0, "s", "wait this long for the autopilot's heartbeat", min=0.5, max=3600.0)
    command_retries: int = param(3, "-", "attempts per command before giving up", min=1, max=20)
    divert_method: str = param("auto", "-", "'auto' (mission re-aim when ArduSoar's SOAR_* parameters exist, "
                               "else reposition), 'mission' or 'reposition'",
                               choices=("auto", "mission", "reposition"))
    max_telemetry_age_s: float = param(3.0, "s", "telemetry older than this counts as a lost link", min=0.1, max=600.0)
    # A take-over mode must be one soarguide can hand back to exactly: its hand-back is the operator's
    # mission (ArduPilot: the mission text, flown in AUTO; PX4: MISSION_START).  Diverting from CRUISE or
    # FBWB would need AUTO (a mission divert) or GUIDED, and the hand-back would leave the aircraft in AUTO
    # on an old item, not in the operator's CRUISE, so those modes are not offered.
    takeover_modes_px4: tuple[str, ...] = param(("MISSION",), "-",
                                                "PX4 modes soarguide may divert from: MISSION only (its hand-back "
                                                "is MISSION_START, which returns to MISSION)", choices=("MISSION",))
    takeover_modes_ardupilot: tuple[str, ...] = param(("AUTO",), "-",
                                                      "ArduPlane modes soarguide may divert from: AUTO only (its "
                                                      "divert and hand-back edit the AUTO mission; from CRUISE or "
                                                      "FBWB the aircraft would be handed back in AUTO)",
                                                      choices=("AUTO",))
    override_clear_s: float = param(30.0, "s", "after an operator override, hands off until the aircraft has been "
                                    "back in a take-over mode this long (flight time), or re-enabled from the "
                                    "dashboard", min=0.0, max=36000.0)
    journal_path: str = param("~/.local/state/soarguide/mission-journal.json", "-",
                              "where the operator's mission is saved before soarguide edits it (restored at the "
                              "next start if soarguide died mid-divert)")


@dataclass(frozen=True)
class GuidanceSettings:
    enabled: bool = param(True, "-", "divert toward clouds (false: watch and rank only)")
    min_climb_mps: float = param(0.15, "m/s", "climb that counts as being in a thermal", min=0.0, max=20.0)
    thermal_confirm_s: float = param(4.0, "s", "climb must last this long (flight time) to count", min=0.0, max=600.0)
    thermal_exit_s: float = param(12.0, "s", "sink for this long after thermalling ends the climb", min=0.0, max=600.0)
    divert_timeout_s: float = param(400.0, "s", "give up a diversion after this much flight time", min=10.0, max=36000.0)
    thermal_min_gain_m: float = param(50.0, "m", "height a climb met during a diversion must gain to count as the "
                                      "thermal used; less is lift passed on the way (a thermal's edge), and the "
                                      "diversion carries on", min=0.0, max=5000.0)
    search_radius_m: float = param(150.0, "m", "at the far estimate without lift, circle this radius once (ArduPilot: a "
                                   "NAV_LOITER_TURNS item in the mission; PX4: its Hold loiter); 0: no search",
                                   min=0.0, max=2000.0)
    search_time_s: float = param(120.0, "s", "flight time spent searching around the far estimate before the cloud "
                                 "is given up", min=0.0, max=3600.0)
    search_sigmas: float = param(2.0, "-", "a tracked cloud's search covers its position's error ellipse out to "
                                 "this many sigma (2: 86 % of a round Gaussian)", min=0.5, max=5.0)
    search_step_m: float = param(80.0, "m", "radius step between the search's circles around a tracked cloud: twice "
                                 "the distance at which ArduSoar's trigger feels a core (about 40 m)", min=10.0,
                                 max=1000.0)
    search_max_radius_m: float = param(450.0, "m", "the widest search circle around a tracked cloud; a cloud known "
                                       "worse than this is searched only this far", min=10.0, max=5000.0)
    learn_leg_m: float = param(0.0, "m", "fly to learn: when the best cloud track is not yet placed well enough to "
                               "be a target, fly a leg this long across its bearing (learn_offset_deg off it) to "
                               "triangulate it, then divert if it is placed; 0: off (the Monte Carlo decides)",
                               min=0.0, max=10000.0)
    learn_offset_deg: float = param(60.0, "deg", "the learning leg's heading off the cloud's bearing (toward the "
                                    "destination's side): 90 is the widest baseline, 0 flies at the cloud",
                                    min=0.0, max=90.0)
    reaim_shift_m: float = param(80.0, "m", "a tracked target whose estimate moves this far re-aims the divert "
                                 "(before its search begins)", min=1.0, max=5000.0)
    thermal_rise_mps: float = param(2.5, "m/s", "rise speed of a thermal, for how far upwind of its cloud the lift "
                                    "is at the aircraft's height (used when a wind estimate is available; 0: aim "
                                    "at the cloud)", min=0.0, max=20.0)
    arrival_radius_m: float = param(200.0, "m", "at the target without lift: mark it visited and resume", min=10.0, max=5000.0)
    max_diversion_m: float = param(6000.0, "m", "never divert to a target farther than this", min=100.0, max=1e6)
    max_data_age_s: float = param(5.0, "s", "stop diverting on detections older than this (wall time)", min=0.1, max=600.0)
    scan_timeout_s: float = param(120.0, "s", "give up a 360 deg overview after this much flight time", min=1.0, max=3600.0)
    scan_coverage: float = param(0.9, "-", "share of the 360 deg that completes an overview", min=0.1, max=1.0)


@dataclass(frozen=True)
class AppSettings:
    frame_source: str = param("tcp://127.0.0.1:14640", "-",
                              "tcp://HOST:PORT (soarguide frame link, e.g. the simulated camera), a camera index "
                              "like 0, an RTSP/GStreamer URL or video file (cv2.VideoCapture), or folder:PATH")
    folder_fps: float = param(5.0, "1/s", "replay rate for folder:PATH sources", min=0.1, max=1000.0)
    time_scale: float = param(1.0, "-", "flight seconds per wall second (the simulator's speed-up; 1 in flight)", min=0.01, max=1000.0)
    executor: str = param("thread", "-", "where the detector runs: 'thread' or 'process' pool", choices=("thread", "process"))
    plugins: tuple[str, ...] = param(("cloud_divert", "geofence_guard", "flight_recorder"), "-",
                                     "mission plugins to load, by name (plugins/ folder or entry points)")
    plugin_dirs: tuple[str, ...] = param((), "-", "more folders to load plugins from (never the current working "
                                         "directory unless named here)")
    recorder_path: str = param("", "-", "flight recorder output file (JSON lines); empty: a new file per session "
                               "in app.recordings_dir, named by its start time")
    recordings_dir: str = param("recordings", "-", "folder of the per-session flight recordings "
                                "(soarguide replay reads the newest)")
    geofence_radius_m: float = param(20000.0, "m", "geofence: no target farther than this from the origin", min=100.0, max=1e7)
    destination_north_m: float = param(10000.0, "m", "mission destination north of the origin, for the ranking bias", min=-1e7, max=1e7)
    destination_east_m: float = param(0.0, "m", "mission destination east of the origin", min=-1e7, max=1e7)


@dataclass(frozen=True)
class WebSettings:
    host: str = param("127.0.0.1", "-", "address the dashboard listens on")
    port: int = param(8080, "-", "TCP port of the dashboard", min=0, max=65535)
    token: str = param("", "-", "bearer token for the control endpoints (or env SOARGUIDE_TOKEN); empty: read-only")
    push_hz: float = param(4.0, "1/s", "WebSocket state pushes per second", min=0.2, max=20.0)


@dataclass(frozen=True)
class Settings:
    detector: DetectorSettings = field(default_factory=DetectorSettings)
    camera: CameraSettings = field(default_factory=CameraSettings)
    skymap: SkyMapSettings = field(default_factory=SkyMapSettings)
    tracks: TrackSettings = field(default_factory=TrackSettings)
    ranking: RankingSettings = field(default_factory=RankingSettings)
    vehicle: VehicleSettings = field(default_factory=VehicleSettings)
    guidance: GuidanceSettings = field(default_factory=GuidanceSettings)
    app: AppSettings = field(default_factory=AppSettings)
    web: WebSettings = field(default_factory=WebSettings)


# --------------------------------------------------------------------------
# Loading and validation
# --------------------------------------------------------------------------

def _is_settings(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _coerce(key: str, tp: Any, value: Any, meta: Mapping[str, Any]) -> Any:
    """Check one leaf value against its declared type and range."""
    origin = getattr(tp, "__origin__", None)
    if origin is tuple:
        item = tp.__args__[0]
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {type(value).__name__}")
        if _is_settings(item):
            return tuple(build(item, v, f"{key}[{i}].") for i, v in enumerate(value))
        # ``choices`` on a list bounds each member (a list of modes, say); ``why`` says what bounds them.
        member_meta = {"choices": meta["choices"]} if meta.get("choices") else {}
        out = tuple(_coerce(f"{key}[{i}]", item, v, member_meta) for i, v in enumerate(value))
        return out
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise ConfigError(f"{key}: expected an integer, got {value!r}")
    elif tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{key}: must be finite, got {value!r}")
    elif tp is str:
        if key == "app.frame_source" and isinstance(value, int) and not isinstance(value, bool) and value >= 0:
            value = str(value)   # a camera index as written on the command line: --set app.frame_source=0
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
    lo, hi = meta.get("min"), meta.get("max")
    if lo is not None and (value < lo or (meta.get("min_exclusive") and value == lo)):
        raise ConfigError(f"{key}: {value!r} is below the minimum {lo}")
    if hi is not None and value > hi:
        raise ConfigError(f"{key}: {value!r} is above the maximum {hi}")
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        raise ConfigError(f"{key}: {value!r} is not one of {', '.join(choices)}")
    return value


def build(cls: type, raw: Mapping[str, Any], prefix: str = "") -> Any:
    """Build settings dataclass ``cls`` from a (partial) nested mapping."""
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{prefix.rstrip('.') or '<root>'}: expected a table, got {type(raw).__name__}")
    hints = get_type_hints(cls)
    names = {f.name: f for f in dataclasses.fields(cls)}
    for key in raw:
        if key not in names:
            raise ConfigError(f"{prefix}{key}: unknown key (known: {', '.join(sorted(names))})")
    values: dict[str, Any] = {}
    for name, f in names.items():
        if name not in raw:
            if f.metadata.get("required"):
                raise ConfigError(f"{prefix}{name}: missing required field ({f.metadata.get('help', '')})")
            continue
        tp = hints[name]
        if _is_settings(tp):
            values[name] = build(tp, raw[name], f"{prefix}{name}.")
        else:
            values[name] = _coerce(f"{prefix}{name}", tp, raw[name], f.metadata)
    obj = cls(**values)
    check = getattr(obj, "check", None)
    if check is not None:
        check()
    return obj


def parse_override(text: str) -> tuple[list[str], Any]:
    """Parse ``section.key=value``; the value is TOML (bare words become strings)."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected KEY=VALUE, e.g. detector.canny.lower=120")
    key, _, value_text = text.partition("=")
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ConfigError(f"--set {text!r}: empty key")
    try:
        value = tomllib.loads(f"v = {value_text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = value_text.strip()
    return key.split("."), value


def merge_override(raw: dict[str, Any], path: list[str], value: Any) -> None:
    node = raw
    for part in path[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"{'.'.join(path)}: {part} is a value, not a table")
        node = child
    node[path[-1]] = value


def read_toml(path: Path) -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: configuration file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None


def load_settings(config_file: str | Path | None = None, overrides: list[str] | tuple[str, ...] = ()) -> Settings:
    """Defaults, then the file, then ``--set`` overrides; validated.

    A relative ``config_file`` that is not in the working directory is looked up among the shipped files,
    so ``config/paper.toml`` works from any folder and in a wheel install.
    """
    from soarguide.resources import resolve_user_path
    raw: dict[str, Any] = read_toml(resolve_user_path(config_file)) if config_file else {}
    for text in overrides:
        path, value = parse_override(text)
        merge_override(raw, path, value)
    return build(Settings, raw)


def describe(cls: type = Settings, prefix: str = "") -> list[tuple[str, Any, str, str]]:
    """Flatten settings into (key, default, unit, meaning) rows, for docs and tests."""
    rows: list[tuple[str, Any, str, str]] = []
    hints = get_type_hints(cls)
    instance = cls()
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if _is_settings(tp):
            rows.extend(describe(tp, f"{prefix}{f.name}."))
        else:
            rows.append((f"{prefix}{f.name}", getattr(instance, f.name), f.metadata.get("unit", ""),
                         f.metadata.get("help", "")))
    return rows


def to_dict(settings: Any) -> dict[str, Any]:
    return dataclasses.asdict(settings)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return str(value)


def render_toml(instance: Any, prefix: str = "") -> str:
    """A settings dataclass instance as commented TOML (units and meanings from the field metadata)."""
    cls = type(instance)
    hints = get_type_hints(cls)
    leaves, tables = [], []
    for f in dataclasses.fields(cls):
        value = getattr(instance, f.name)
        if _is_settings(hints[f.name]):
            tables.append(render_toml(value, f"{prefix}{f.name}."))
        else:
            unit = f.metadata.get("unit", "")
            note = f"  # [{unit}] {f.metadata.get('help', '')}" if unit and unit != "-" else f"  # {f.metadata.get('help', '')}"
            leaves.append(f"{f.name} = {_toml_value(value)}{note}")
    text = ""
    if leaves:
        text += f"[{prefix.rstrip('.')}]\n" + "\n".join(leaves) + "\n\n"
    return text + "".join(tables)


def default_toml() -> str:
    """The defaults as a commented TOML document (what config/default.toml holds)."""
    return render_toml(Settings())


if __name__ == "__main__":
    print("# soarguide default configuration: the paper's values (Tables 2 to 4), with the learned\n"
          "# tile classifier as the detector (config/paper.toml selects the paper's method).  Generated by\n"
          "# `python -m soarguide.settings`; tests check it matches the code.\n"
          "# Units in brackets.  Any key can be overridden with --set section.key=value.\n")
    print(default_toml().rstrip())
