"""The shipped ROS parameter files: every key is declared by a node, no value repeats
its default (defaults are written once, in the code that declares them)."""

from pathlib import Path

import pytest
import yaml

from msgs_util.graph_config import GRAPH_PARAMETERS

ROOT = Path(__file__).resolve().parents[1]
FILES = (
    "ros_ws/src/uav_rompc/config/graph.yaml",
    "ros_ws/src/uav_rompc/config/realtime.yaml",
    "ros_ws/src/fom_sim/config/plant.yaml",
)
ROS_BUILTIN = {"use_sim_time": False}


def declared_defaults() -> dict:
    """Every parameter a node of the graph declares, with its default."""
    from fom_sim.plant_node import PARAMETERS as PLANT
    from uav_rompc.mpc_node import FAULT_LISTS
    from uav_rompc.mpc_node import PARAMETERS as MPC

    out = {name: default for name, (default, _) in GRAPH_PARAMETERS.items()}
    for spec in (MPC, PLANT):
        for name, (default, _) in spec.items():
            assert name not in out, f"parameter {name!r} declared twice"
            out[name] = default
    out.update({name: [] for name in FAULT_LISTS})
    return out | ROS_BUILTIN


def _parameters(path: Path) -> dict:
    data = yaml.safe_load(path.read_text())
    assert isinstance(data, dict) and set(data) == {"/**"}, f"{path}: one /** section"
    params = data["/**"]["ros__parameters"]
    assert isinstance(params, dict), f"{path}: ros__parameters must be a mapping"
    return params


def violations(path: Path) -> list[str]:
    """What is wrong with a parameter file: keys no node declares, repeated defaults."""
    defaults = declared_defaults()
    out = []
    for key, value in _parameters(path).items():
        if key not in defaults:
            out.append(f"{path.name}: {key!r} is declared by no node")
        elif value == defaults[key]:
            out.append(f"{path.name}: {key} repeats its default {value!r}")
    return out


@pytest.mark.parametrize("name", FILES)
def test_a_parameter_file_sets_only_declared_parameters_away_from_their_defaults(name):
    assert violations(ROOT / name) == []


def test_the_checker_catches_a_repeated_default_and_an_unknown_key(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    duration: 60.0\n    durration: 5.0\n")
    assert violations(bad) == [
        "bad.yaml: duration repeats its default 60.0",
        "bad.yaml: 'durration' is declared by no node",
    ]


def test_realtime_yaml_switches_the_mode():
    assert _parameters(ROOT / FILES[1]) == {"mode": "realtime"}
