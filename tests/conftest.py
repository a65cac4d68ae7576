"""Shared fixtures: trimmed and linearised CFD models built once per test session.

One BLAS thread, set before numpy loads and inherited by every node process a test
starts, as ./run.sh and scripts/montecarlo.sh do: the graph tests assert that a lockstep
graph equals the reference simulator exactly (0.0), which needs the reference in this
process and the nodes to sum their products in the same order. (With a 2-thread BLAS
here and 1 thread in the nodes, which a bench module's import used to cause, they
differed by 4e-15.)
"""

import os
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import pytest

from offline.cfd.build import CFDConfig, build_cfd_model
from offline.cfd.mesh import MeshSpec


@pytest.fixture(scope="session")
def cfd_level1():
    """Level-1 model (n_CFD = 2,560): fast, for checks that hold on any mesh."""
    return build_cfd_model(CFDConfig(mesh=MeshSpec(level=1)))


@pytest.fixture(scope="session")
def wing3d_level0(tmp_path_factory):
    """The 3-D wing on its coarsest mesh (level 0, n_CFD = 1,280): seconds to build."""
    from offline.cfd3d.build import Wing3DConfig, build_wing3d_model
    from offline.cfd3d.mesh import Mesh3DSpec

    cache = tmp_path_factory.mktemp("cfd3d_level0")
    return build_wing3d_model(Wing3DConfig(mesh=Mesh3DSpec(level=0)), cache_dir=cache)


# the main job's cache (tests/test_pipeline_section2d.py): the section's default mesh is
# built once per suite, by whichever of the two asks first (the key is its inputs and
# code digest)
OFFLINE_CACHE = Path(__file__).resolve().parents[1] / ".cache" / "offline"


@pytest.fixture(scope="session")
def cfd_section_level2():
    """The 2-D section on its default mesh (level 2, n_CFD = 10,240), as its main job
    builds it (tests/test_pipeline_section2d.py)."""
    return build_cfd_model(CFDConfig(), cache_dir=OFFLINE_CACHE)


@pytest.fixture(scope="session")
def aero_level1(cfd_level1):
    """The level-1 CFD model as the stages take it (model interface (a), grid order)."""
    from offline.aero_model import model_from_cfd

    return model_from_cfd(cfd_level1)


@pytest.fixture(scope="session")
def rom_level1(aero_level1):
    """ROM stage (scaled BT of order 8 with static correction, gains) on the level-1 model."""
    from offline.synthesis.rom_stage import build_rom_stage
    from offline.synthesis.settings import ROMSettings, SynthesisConfig

    return build_rom_stage(aero_level1, SynthesisConfig(rom=ROMSettings(order=8)), None)


@pytest.fixture(scope="session")
def controller_stage_level1(aero_level1, rom_level1, tmp_path_factory):
    """``(cache_dir, stage, bundle_path)``: the controller stage of the level-1 model (ROM
    order 8, the paper's tau = 1000), the first build into a cache of its own."""
    from offline.synthesis.controller_stage import build_controller_stage
    from offline.synthesis.settings import ROMSettings, SynthesisConfig

    cache = tmp_path_factory.mktemp("controller_cache")
    path = tmp_path_factory.mktemp("bundle") / "controller_bundle.npz"
    config = SynthesisConfig(rom=ROMSettings(order=8))
    return cache, build_controller_stage(aero_level1, rom_level1, config, cache, path), path


@pytest.fixture(scope="session")
def bundle_level1(controller_stage_level1):
    """Controller bundle of the level-1 model, as the graph's nodes load it."""
    from rompc_core.controller_bundle import load_controller_bundle

    return load_controller_bundle(controller_stage_level1[2])


@pytest.fixture(autouse=True)
def _loopback_only(monkeypatch):
    """Every test's DDS traffic stays on loopback, also when the caller's environment did
    not come from scripts/setup_env.sh (rcl reads it at init; subprocesses inherit it)."""
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


@pytest.fixture(scope="session")
def bundle_level1_file(bundle_level1, tmp_path_factory):
    """The level-1 bundle saved as a file, as the graph's nodes load it."""
    from rompc_core.controller_bundle import save_controller_bundle

    path = tmp_path_factory.mktemp("bundle_file") / "controller_bundle.npz"
    b = bundle_level1
    save_controller_bundle(path, b.arrays, b.meta, b.config)
    return path


def bag_with_extra(bag, out, extra: dict, types: dict):
    """A copy of the recording ``bag`` (a real MCAP bag, written by our writer) with the
    serialized messages ``extra[topic]`` appended after the recorded ones: recorded
    garbage, as a realtime recorder hears it from a forger. ``types``: topic -> type of
    every topic (``msgs_util.wire.topic_types`` keys, relative names made absolute)."""
    from uav_rompc.mcap_bag import BagWriter, read_bag

    full = {("/" + t).replace("//", "/"): v for t, v in types.items()}
    writer = BagWriter(out)
    for topic, msgs in read_bag(bag, decode=False).items():
        writer.add_topic(topic, full[topic])
        for m in msgs:
            writer.write(topic, m.data, m.log_time, m.publish_time, m.sequence)
    for topic, msgs in extra.items():
        for data in msgs:
            writer.write(topic, data, 10**12)
    writer.close()
    return out
