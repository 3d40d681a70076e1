"""Property-based fuzzing: the documented clear errors, and nothing else, for any input."""

import string

import numpy as np
from hypothesis import HealthCheck, given, settings as hsettings, strategies as st

from soarguide.detector import FrameError, create_detector
from soarguide.evaluation.datasets import DatasetError, load_tile_dataset
from soarguide.settings import ConfigError, DetectorSettings, Settings, build
from soarguide.sim.scenario import Scenario

DETECTORS = {"canny_hough": create_detector(DetectorSettings(method="canny_hough"), smoothing=False),
             "tile_classifier": create_detector(DetectorSettings(method="tile_classifier"), smoothing=False)}

shapes = st.one_of(
    st.tuples(st.integers(0, 80), st.integers(0, 160)),
    st.tuples(st.integers(0, 80), st.integers(0, 160), st.integers(0, 5)),
    st.tuples(st.integers(0, 4), st.integers(0, 4), st.integers(0, 4), st.integers(0, 3)),
)
dtypes = st.sampled_from([np.uint8, np.uint16, np.float32, np.float64, np.int8, np.bool_])


@hsettings(max_examples=150, deadline=None)
@given(shapes, dtypes, st.integers(0, 2**32 - 1), st.sampled_from(sorted(DETECTORS)))
def test_detector_input(shape, dtype, seed, method):
    rng = np.random.default_rng(seed)
    img = (rng.random(shape) * 255).astype(dtype)
    det = DETECTORS[method]
    assert det.name == method   # the shipped model loads; no silent fallback
    try:
        r = det.detect(img)
    except FrameError as exc:
        assert str(exc)
        return
    assert r.score.shape == (4, 4) and np.isfinite(r.score).all() and (r.score >= 0).all()
    assert np.isfinite(r.evidence).all() and (r.evidence >= 0).all()


toml_values = st.recursive(
    st.one_of(st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True),
              st.text(max_size=8)),
    lambda children: st.one_of(st.lists(children, max_size=3),
                               st.dictionaries(st.text(string.ascii_lowercase + "_", max_size=12), children,
                                               max_size=4)),
    max_leaves=12)
known_sections = st.dictionaries(
    st.sampled_from(["detector", "camera", "skymap", "ranking", "vehicle", "guidance", "app", "web", "nope"]),
    st.dictionaries(st.sampled_from(["canny", "lower", "url", "port", "hfov_deg", "plugins", "enabled", "grid",
                                     "half_life_s", "x"]), toml_values, max_size=3),
    max_size=3)


@hsettings(max_examples=300, deadline=None)
@given(known_sections)
def test_config_loader(raw):
    try:
        s = build(Settings, raw)
    except ConfigError as exc:
        assert str(exc).split(":")[0]  # names a key
        return
    assert isinstance(s, Settings)


@hsettings(max_examples=150, deadline=None)
@given(st.dictionaries(st.sampled_from(["name", "strategy", "finish_east_m", "finish_north_m", "glider",
                                        "thermals", "clouds", "perception", "bogus"]), toml_values, max_size=6))
def test_scenario_parser(raw):
    try:
        sc = build(Scenario, raw)
    except ConfigError as exc:
        assert str(exc)
        return
    assert sc.name and sc.strategy


csv_cells = st.text(alphabet=string.ascii_letters + string.digits + "_.,-\" ", max_size=12)


@hsettings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.lists(csv_cells, min_size=0, max_size=6), max_size=6), st.booleans())
def test_labels_parser(tmp_path_factory, rows, good_header):
    root = tmp_path_factory.mktemp("ds")
    (root / "frames").mkdir()
    (root / "frames" / "a_1.jpg").write_bytes(b"")
    header = "frame,row,col,label" if good_header else ",".join(rows[0]) if rows else ""
    text = header + "\n" + "\n".join(",".join(r) for r in rows)
    (root / "labels.csv").write_text(text)
    try:
        ds = load_tile_dataset(root)
    except DatasetError as exc:
        assert "labels.csv" in str(exc) or str(root) in str(exc)
        return
    assert all(f.labels.ndim == 2 for f in ds.frames)
