"""EngineConfig: the paper's defaults, the documented open choices, files, and every refusal as one ConfigError line."""

import dataclasses
import json

import pytest
from conftest import one_line_error

from gfvla_data.config import EngineConfig
from gfvla_data.errors import ConfigError


def refuses(call, *needles) -> str:
    return one_line_error(ConfigError, call, *needles)


def test_paper_defaults():
    c = EngineConfig()
    assert (c.window_s, c.quantum_m, c.mi_threshold) == (1.0, 0.01, 0.05)
    assert (c.ho_distance_m, c.oo_distance_m, c.trend_samples) == (0.15, 0.2, 20)
    assert c.window_samples(30.0) == 30 and c.window_samples(29.97) == 30 and c.window_samples(1.0) == 2


def test_open_choice_defaults():
    c = EngineConfig()
    assert c.trend_rule == "majority"  # the paper's words: most recent differences negative
    assert c.window_mode == "centered"  # offline
    assert c.planar is False
    assert c.estimator == "plugin"
    assert c.smoothing_samples == 5
    assert c.deadband_m == pytest.approx(0.003)
    assert c.confirm_eoo_by_release is True
    assert c.min_segment_s == 0.0
    assert c.rigid_coupling is True and c.rigid_ratio == pytest.approx(0.5)
    assert c.refine_boundaries is True  # offline only
    assert c.eoo_partner == "last_placed" and c.eoo_partner_stays is True  # offline only
    assert c.online is False and c.lookahead_frames == 0  # offline; online: decided at the frame itself
    names = [f.name for f in dataclasses.fields(EngineConfig)]
    assert len(names) == 21, "a new option needs its default checked here"
    c.validate()


def test_to_dict_from_dict_round_trip():
    c = EngineConfig(window_s=0.5, planar=True, trend_rule="slope", estimator="miller_madow", trend_samples=8)
    assert EngineConfig.from_dict(c.to_dict()) == c
    assert EngineConfig.from_dict({}) == EngineConfig()


def test_from_yaml_file(tmp_path):
    p = tmp_path / "engine.yaml"
    p.write_text(
        "# tuned for a 60 fps camera\nwindow_s: 0.5\nmi_threshold: 0.1\nwindow_mode: causal\nplanar: true\n"
        "trend_samples: 10\n"
    )
    c = EngineConfig.from_file(p)
    assert (c.window_s, c.mi_threshold, c.window_mode, c.planar, c.trend_samples) == (
        0.5,
        0.1,
        "causal",
        True,
        10,
    )
    assert c.quantum_m == 0.01  # the rest stays at the defaults


def test_from_json_file(tmp_path):
    p = tmp_path / "engine.json"
    p.write_text(json.dumps({"oo_distance_m": 0.25, "estimator": "miller_madow", "deadband_m": 0}))
    c = EngineConfig.from_file(p)
    assert (c.oo_distance_m, c.estimator, c.deadband_m) == (0.25, "miller_madow", 0)


def test_empty_yaml_file_is_the_defaults(tmp_path):
    p = tmp_path / "empty.yaml"
    p.write_text("# nothing changed\n")
    assert EngineConfig.from_file(p) == EngineConfig()


def test_unknown_option_named_with_the_known_ones(tmp_path):
    p = tmp_path / "engine.yaml"
    p.write_text("window_s: 1.0\nmi_treshold: 0.1\n")
    msg = refuses(
        lambda: EngineConfig.from_file(p), str(p), "unknown option(s) ['mi_treshold']", "known options are"
    )
    for f in dataclasses.fields(EngineConfig):
        assert f.name in msg
    refuses(lambda: EngineConfig.from_dict({"fps": 30}, source="cli"), "cli:", "'fps'")


@pytest.mark.parametrize(
    "name,value",
    [
        ("window_s", 0.0),
        ("window_s", -1.0),
        ("quantum_m", 0.0),
        ("mi_threshold", -0.01),
        ("ho_distance_m", 0.0),
        ("oo_distance_m", -0.2),
        ("trend_samples", 1),
        ("smoothing_samples", 0),
        ("deadband_m", -0.001),
        ("min_segment_s", -0.1),
        ("window_s", float("nan")),
        ("rigid_ratio", -0.1),
    ],
)
def test_out_of_range(name, value):
    refuses(lambda: EngineConfig.from_dict({name: value}), name, "out of range")


def test_boundary_values_accepted():
    c = EngineConfig.from_dict(
        {"mi_threshold": 0.0, "trend_samples": 2, "smoothing_samples": 1, "deadband_m": 0.0}
    )
    assert (c.mi_threshold, c.trend_samples, c.smoothing_samples, c.deadband_m) == (0.0, 2, 1, 0.0)


@pytest.mark.parametrize(
    "name,value",
    [
        ("trend_rule", "mean"),
        ("window_mode", "online"),
        ("estimator", "ksg"),
        ("window_mode", "Centered"),
        ("eoo_partner", "previous"),
    ],
)
def test_bad_enum_values(name, value):
    msg = refuses(lambda: EngineConfig.from_dict({name: value}), name, repr(value), "is not one of")
    allowed = {
        "trend_rule": "majority",
        "window_mode": "causal",
        "estimator": "miller_madow",
        "eoo_partner": "nearest",
    }[name]
    assert allowed in msg


@pytest.mark.parametrize(
    "name,value",
    [
        ("window_s", "1s"),
        ("quantum_m", "1e-2"),
        ("trend_samples", 20.5),
        ("trend_samples", "20"),
        ("planar", "no"),
        ("confirm_eoo_by_release", 0),
        ("window_s", True),
        ("window_s", float("inf")),
        ("mi_threshold", None),
        ("estimator", ["plugin"]),
    ],
)
def test_wrong_types_are_config_errors(name, value):
    """A YAML value of the wrong type is a one-line ConfigError, never a TypeError deep in the engine; note
    that YAML reads `1e-2` (no dot) as a string and `no` as false, but JSON's "no" stays a string."""
    refuses(lambda: EngineConfig.from_dict({name: value}), name)


def test_ints_accepted_for_float_options(tmp_path):
    p = tmp_path / "engine.yaml"
    p.write_text("window_s: 2\nmin_segment_s: 0\n")
    c = EngineConfig.from_file(p)
    assert c.window_s == 2 and c.window_samples(30.0) == 60


def test_unparsable_yaml_and_json(tmp_path):
    p = tmp_path / "engine.yaml"
    p.write_text("window_s: [1.0\nquantum_m: 0.01\n")
    refuses(lambda: EngineConfig.from_file(p), str(p), "not valid YAML/JSON", "fix the syntax")
    p = tmp_path / "engine.json"
    p.write_text('{"window_s": 1.0,}')
    refuses(lambda: EngineConfig.from_file(p), str(p), "not valid YAML/JSON")


def test_not_a_mapping_and_missing_file(tmp_path):
    p = tmp_path / "engine.yaml"
    p.write_text("- window_s\n- 1.0\n")
    refuses(lambda: EngineConfig.from_file(p), str(p), "expected a mapping", "list")
    refuses(lambda: EngineConfig.from_file(tmp_path / "absent.yaml"), "absent.yaml", "cannot read config")


def test_numpy_scalars_accepted():
    import numpy as np

    c = EngineConfig.from_dict(
        {"window_s": np.float64(0.5), "trend_samples": np.int64(8), "planar": np.bool_(True)}
    )
    assert c.window_samples(30.0) == 15 and c.trend_samples == 8 and c.planar


def test_value_errors_from_a_file_name_the_file(tmp_path):
    p = tmp_path / "engine.yaml"
    p.write_text("window_s: 0\n")
    refuses(lambda: EngineConfig.from_file(p), str(p), "window_s=0", "out of range")
    p.write_text("estimator: ksg\n")
    refuses(lambda: EngineConfig.from_file(p), str(p), "'ksg'", "is not one of")
    p.write_text("quantum_m: 1e-2\n")  # YAML 1.1: no dot, so a string
    refuses(lambda: EngineConfig.from_file(p), str(p), "quantum_m='1e-2'", "must be a number")
