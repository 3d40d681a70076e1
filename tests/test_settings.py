"""Configuration: defaults from the paper, validation naming the key, overrides."""

import tomllib

import pytest

from soarguide.settings import ConfigError, Settings, build, describe, load_settings, parse_override
from conftest import REPO


def test_defaults_are_the_papers_values():
    d = Settings().detector
    assert (d.frame.width, d.canny.lower, d.canny.upper) == (1024, 150, 300)
    assert (d.circles.dp, d.circles.min_dist, d.circles.param1, d.circles.param2) == (7, 12, 10, 20)
    assert (d.circles.min_radius, d.circles.max_radius) == (5, 20)
    assert (d.lines.rho, d.lines.theta_deg, d.lines.threshold) == (100, 90, 10)
    assert (d.lines.min_line_length, d.lines.max_line_gap) == (10, 15)
    assert (d.grid.rows, d.grid.cols, d.grid.excluded_bottom_rows) == (4, 4, 1)
    assert (d.colour.min_channel, d.colour.min_red_blue_ratio) == (120, 0.6)
    assert d.decision.threshold == 7


def test_default_toml_file_matches_the_code():
    with open(REPO / "config" / "default.toml", "rb") as fh:
        assert build(Settings, tomllib.load(fh)) == Settings()


def test_every_parameter_has_a_unit_and_a_meaning():
    for key, _default, unit, meaning in describe():
        assert unit and meaning, key


def test_unknown_key_is_named(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[detector.canny]\nlowr = 3\n")
    with pytest.raises(ConfigError, match=r"detector\.canny\.lowr: unknown key"):
        load_settings(p)


@pytest.mark.parametrize("text, key", [
    ('[detector.canny]\nlower = "high"\n', "detector.canny.lower: expected a number"),
    ("[detector.grid]\nrows = 2.5\n", "detector.grid.rows: expected an integer"),
    ("[detector.circles]\nenabled = 1\n", "detector.circles.enabled: expected true or false"),
    ("[detector.canny]\nlower = -1\n", "detector.canny.lower: -1.0 is below the minimum"),
    ("[detector.colour]\nsample = 'middle'\n", "detector.colour.sample: 'middle' is not one of"),
    ("[detector.canny]\nlower = 400\n", "detector.canny.lower: must not exceed"),
    ("[detector.grid]\nrows = 2\nexcluded_bottom_rows = 2\n", "detector.grid.excluded_bottom_rows"),
    ("detector = 3\n", "detector: expected a table"),
])
def test_bad_values_fail_naming_the_key(tmp_path, text, key):
    p = tmp_path / "c.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_settings(p)
    assert key in str(info.value)


def test_invalid_toml_and_missing_file_are_clear(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[detector\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_settings(bad)
    with pytest.raises(ConfigError, match="not found"):
        load_settings(tmp_path / "nope.toml")


def test_overrides_apply_on_top_of_the_file(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[detector.canny]\nlower = 100\nupper = 250\n")
    s = load_settings(p, ["detector.canny.lower=120", "detector.colour.sample=patch", "web.port=9000"])
    assert s.detector.canny.lower == 120 and s.detector.canny.upper == 250
    assert s.detector.colour.sample == "patch" and s.web.port == 9000


def test_override_syntax_errors():
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        parse_override("detector.canny.lower")
    with pytest.raises(ConfigError, match="unknown key"):
        load_settings(None, ["detector.nothing=1"])


def test_a_camera_index_is_accepted_as_written():
    from soarguide.settings import load_settings
    assert load_settings(None, ["app.frame_source=0"]).app.frame_source == "0"
    with pytest.raises(ConfigError, match="app.frame_source: expected a string"):
        load_settings(None, ["app.frame_source=-1"])
    with pytest.raises(ConfigError, match="vehicle.url: expected a string"):
        load_settings(None, ["vehicle.url=0"])
