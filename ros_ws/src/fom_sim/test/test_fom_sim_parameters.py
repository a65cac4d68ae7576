"""colcon test of fom_sim: the plant node's parameters are described and their defaults
are values the node accepts."""

from fom_sim.plant_node import PARAMETERS
from rompc_core.draws import DRAW_MODES


def test_every_parameter_has_a_description():
    for name, (_, text) in PARAMETERS.items():
        assert isinstance(text, str) and len(text) > 10, name


def test_the_defaults_are_a_valid_run():
    d = {name: default for name, (default, _) in PARAMETERS.items()}
    assert d["disturbance"] in DRAW_MODES and d["noise"] in DRAW_MODES
    assert d["duration"] > 0 and round(d["duration"] / 0.05) * 0.05 == d["duration"]
    assert 0.0 <= d["measurement_drop_probability"] <= 1.0
    assert d["command_timeout"] > 0 and d["step_timeout"] > 0
    assert len(d["safe_command"]) == 2
