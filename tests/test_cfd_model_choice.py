"""The ``cfd.model`` switch of the configuration: the 2-D section (default) or the 3-D
wing, each with its own sections; the other model's sections are refused by name."""

from __future__ import annotations

import pytest

from offline.cfd.build import CFDConfig
from offline.cfd3d.build import DEFAULT_CD0, Wing3DConfig
from offline.config import ConfigError, cfd_config_from_dict, cfd_model_config_from_dict


def test_the_section_is_the_default_and_the_wing_is_chosen_with_its_sections():
    assert isinstance(cfd_model_config_from_dict({}), CFDConfig)
    assert isinstance(cfd_model_config_from_dict({"cfd": {"model": "section2d"}}), CFDConfig)
    config = cfd_model_config_from_dict(
        {
            "cfd": {"model": "wing3d"},
            "mesh3d": {"level": 0, "farfield_mac": 30},
            "wing3d": {"cd0": 0.1},
            "flight": {"v0": 28.0},
            "rom": {"order": 20},
        }
    )
    assert isinstance(config, Wing3DConfig)
    assert config.mesh.level == 0 and config.mesh.farfield_mac == 30.0
    assert config.cd0 == 0.1 and config.flight.v0 == 28.0
    assert cfd_model_config_from_dict({"cfd": {"model": "wing3d"}}).cd0 == DEFAULT_CD0


@pytest.mark.parametrize(
    ("data", "names"),
    [
        ({"cfd": {"model": "wing3d"}, "uav": {"mass": 20}}, ["uav", "section2d"]),
        ({"cfd": {"model": "wing3d"}, "mesh": {"level": 1}}, ["mesh", "section2d"]),
        ({"mesh3d": {"level": 1}}, ["mesh3d", "wing3d"]),
        ({"wing3d": {"cd0": 0.1}}, ["wing3d"]),
        ({"cfd": {"model": "wing2d"}}, ["cfd.model", "wing3d"]),
        ({"cfd": {"model": "wing3d"}, "mesh3d": {"level": 9}}, ["mesh3d.level"]),
        ({"cfd": {"model": "wing3d"}, "wing3d": {"cd0": -1}}, ["wing3d.cd0"]),
        ({"cfd": {"model": "wing3d"}, "mesh3d": {"cells": 3}}, ["mesh3d.cells"]),
        ({"cfd": {"model": "wing3d"}, "meshes": {}}, ["meshes"]),
    ],
)
def test_the_wrong_sections_are_refused_by_name(data, names):
    with pytest.raises(ConfigError) as info:
        cfd_model_config_from_dict(data)
    for name in names:
        assert name in str(info.value)


def test_commands_that_build_the_section_only_refuse_the_wing():
    with pytest.raises(ConfigError, match="2-D section only"):
        cfd_config_from_dict({"cfd": {"model": "wing3d"}})
    assert isinstance(cfd_config_from_dict({"cfd": {"model": "section2d"}}), CFDConfig)
