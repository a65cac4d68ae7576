"""The ``cfd.model`` switch of the configuration: the 3-D wing (default) or the 2-D
section, each with its own sections; the other model's sections are refused by name;
the synthesis defaults that differ by model, under what a configuration sets."""

from __future__ import annotations

import pytest

from offline.cfd.build import CFDConfig
from offline.cfd.steady import SteadyOptions
from offline.cfd3d.build import DEFAULT_CD0, WING_STEADY, Wing3DConfig
from offline.config import (
    ConfigError,
    cfd_config_from_dict,
    cfd_model_config_from_dict,
    cfd_model_name,
    synthesis_config_from_dict,
)


def test_the_wing_is_the_default_and_the_section_is_chosen_with_its_sections():
    assert isinstance(cfd_model_config_from_dict({}), Wing3DConfig)
    assert cfd_model_name({}) == "wing3d"
    assert cfd_model_name({"cfd": {"model": "section2d"}}) == "section2d"
    assert isinstance(cfd_model_config_from_dict({"cfd": {"model": "section2d"}}), CFDConfig)
    section = cfd_model_config_from_dict({"cfd": {"model": "section2d"}, "mesh": {"level": 1}})
    assert section.mesh.level == 1
    config = cfd_model_config_from_dict(
        {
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


def test_the_wing_has_its_own_steady_tolerance_under_what_the_configuration_sets():
    """The wing's steady solves stop at 1e-10 (its roundoff floor is about 1e-11,
    ``WING_STEADY``); the section keeps the shared 1e-11; given keys override either,
    and the others keep the model's defaults."""
    assert cfd_model_config_from_dict({}).steady == WING_STEADY
    assert WING_STEADY.rel_tol == 1e-10
    assert Wing3DConfig().steady == WING_STEADY
    section = cfd_model_config_from_dict({"cfd": {"model": "section2d"}})
    assert section.steady == SteadyOptions() and section.steady.rel_tol == 1e-11
    wing = cfd_model_config_from_dict({"steady": {"max_iter": 30}})
    assert wing.steady.rel_tol == 1e-10 and wing.steady.max_iter == 30
    assert cfd_model_config_from_dict({"steady": {"rel_tol": 1e-9}}).steady.rel_tol == 1e-9
    with pytest.raises(ConfigError, match="steady.rel_tol"):
        cfd_model_config_from_dict({"steady": {"rel_tol": 2.0}})


@pytest.mark.parametrize(
    ("data", "names"),
    [
        ({"uav": {"mass": 20}}, ["uav", "section2d"]),  # the default model is the wing
        ({"cfd": {"model": "wing3d"}, "mesh": {"level": 1}}, ["mesh", "section2d"]),
        ({"cfd": {"model": "section2d"}, "mesh3d": {"level": 1}}, ["mesh3d", "wing3d"]),
        ({"cfd": {"model": "section2d"}, "wing3d": {"cd0": 0.1}}, ["wing3d"]),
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


def test_the_synthesis_defaults_follow_the_model_under_what_the_configuration_sets():
    wing, section = (synthesis_config_from_dict({}, model=m).rom for m in ("wing3d", "section2d"))
    plain = synthesis_config_from_dict({}).rom  # an imported model: the plain defaults
    assert (wing.order, wing.shift_reuse) == (0, 32)  # the tail criterion, 32 ADI steps per LU
    assert (section.order, section.shift_reuse) == (plain.order, plain.shift_reuse) == (20, 8)
    given = synthesis_config_from_dict({"rom": {"order": 40}}, model="wing3d").rom
    assert (given.order, given.shift_reuse) == (40, 32)
    with pytest.raises(ConfigError, match="rom.order"):
        synthesis_config_from_dict({"rom": {"order": "many"}}, model="wing3d")
