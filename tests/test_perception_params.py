"""The perception section of the configuration: validated, one-line errors."""

import pytest

from robotnav.core.configschema import Context, load_section
from robotnav.core.errors import ConfigError
from robotnav.perception.params import PerceptionParams


def test_defaults_load_and_keys_are_checked():
    p = load_section(PerceptionParams, {"local_size_m": 8.0, "confirm_hits": 3}, Context("x.yaml"))
    assert p.local_size_m == 8.0 and p.confirm_hits == 3
    with pytest.raises(ConfigError, match=r"x.yaml: perception.local_sise_m"):
        load_section(PerceptionParams, {"local_sise_m": 8.0}, Context("x.yaml"), "perception")
    with pytest.raises(ConfigError, match=r"perception.gate_chi2: expected a number > 0"):
        load_section(PerceptionParams, {"gate_chi2": -1}, Context("x.yaml"), "perception")


def test_cross_field_rules():
    with pytest.raises(ConfigError, match=r"perception.occupied_log_odds: expected a number < max_log_odds"):
        load_section(PerceptionParams, {"occupied_log_odds": 3.0}, Context("x.yaml"), "perception")
    with pytest.raises(ConfigError, match=r"perception.local_resolution_m"):
        load_section(PerceptionParams, {"local_size_m": 0.5, "local_resolution_m": 0.2}, Context("x.yaml"),
                     "perception")
    with pytest.raises(ConfigError, match=r"perception.reversal_prior: expected a number < 1 - maneuver_prior"):
        load_section(PerceptionParams, {"maneuver_prior": 0.5, "reversal_prior": 0.5}, Context("x.yaml"),
                     "perception")
