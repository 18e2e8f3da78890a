"""Shared fixtures: Warp initialised once per session, a `device` fixture over cpu and cuda:0."""

import pytest
import warp as wp

from shrinkwarp.device import init_warp

init_warp()

DEVICES = ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])


def pytest_addoption(parser):
    parser.addoption("--run-validation", action="store_true", help="run the long physics validations")


def pytest_collection_modifyitems(config, items):
    # tests that take the cuda_device fixture carry the `cuda` marker, so `-m cuda` (or `-k cuda`,
    # which also matches the `device` fixture's cuda:0 cases) selects every GPU test by itself
    for item in items:
        if "cuda_device" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.cuda)
    if config.getoption("--run-validation"):
        return
    skip = pytest.mark.skip(reason="long validation: pass --run-validation")
    for item in items:
        if "validation" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="session", autouse=True)
def _load_kernels():
    """Compile the step kernels once per device, so each test does not pay for it."""
    from shrinkwarp.kernels.step import STEP_KERNELS

    for device in DEVICES:
        for kernels in STEP_KERNELS.values():
            kernels.step_cells.module.load(wp.get_device(device))


@pytest.fixture(params=DEVICES)
def device(request):
    return request.param


@pytest.fixture
def cuda_device():
    if "cuda:0" not in DEVICES:
        pytest.skip("no CUDA device")
    return "cuda:0"
