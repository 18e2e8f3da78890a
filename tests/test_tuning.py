"""The register caps of step_cells and contact_forces (tuning experiments of issue 5) change no result."""

import numpy as np
import pytest
import warp as wp

from helpers import make_solver
from shrinkwarp.kernels.step import STEP_KERNELS, step_kernels


def _state(solver):
    s = solver.state
    return [a.numpy() for a in (s.gear_u, s.gear_phi, s.beam_break_step, s.beam_break_value, s.sample_broken)]


def test_capped_variant_is_built_once_and_apart():
    assert step_kernels(wp.float32) is STEP_KERNELS[wp.float32]
    capped = step_kernels(wp.float32, 40)
    assert step_kernels(wp.float32, 40) is capped
    assert capped.step_cells is not STEP_KERNELS[wp.float32].step_cells
    assert capped.step_cells.options["cuda_max_registers"] == 40
    assert capped.beam_pass is not STEP_KERNELS[wp.float32].beam_pass  # a whole set, same signatures
    assert "cuda_max_registers" not in capped.contact_forces.options
    both = step_kernels(wp.float32, 40, 64)
    assert both is not capped and step_kernels(wp.float32, 40, 64) is both
    assert both.step_cells.options["cuda_max_registers"] == 40
    assert both.contact_forces.options["cuda_max_registers"] == 64
    contact_only = step_kernels(wp.float32, contact_forces_max_registers=64)
    assert "cuda_max_registers" not in contact_only.step_cells.options
    assert contact_only.contact_forces.options["cuda_max_registers"] == 64
    assert step_kernels(wp.float32, None, None) is STEP_KERNELS[wp.float32]


def test_capped_variant_leaves_the_shared_module_as_it_was():
    shared = STEP_KERNELS[wp.float32].beam_pass.module
    before = shared.get_module_hash()
    assert step_kernels(wp.float64, 52).step_cells.module is not shared
    assert shared.get_module_hash() == before  # its compiled binaries stay valid


@pytest.mark.parametrize("cap", [40.5, True, 8, 300])
def test_bad_caps_are_refused(cap):
    with pytest.raises((TypeError, ValueError)):
        step_kernels(wp.float32, cap)
    with pytest.raises((TypeError, ValueError)):
        step_kernels(wp.float32, contact_forces_max_registers=cap)


@pytest.mark.parametrize("caps", [{"step_cells_max_registers": 40}, {"step_cells_max_registers": 64},
                                  {"contact_forces_max_registers": 48}, {"contact_forces_max_registers": 64}])
def test_register_cap_gives_the_same_run(cuda_device, caps):
    # CUDA only: the cap is a CUDA option (the CPU build ignores it, and compiling the variant's
    # module for the CPU would cost the suite 17 s for nothing)
    # without the screen contact_forces evaluates every candidate (with it, the screened list of
    # these small layers is empty at most steps), so the capped contact kernel has work
    kwargs = dict(radius=5.0, samples=2, device=cuda_device, rate=1e-3, d_max=0.3, screen_contacts=False)
    plain, capped = make_solver(**kwargs), make_solver(**caps, **kwargs)
    no_contact = make_solver(**{**kwargs, "contact_modulus": 0.0})
    kernel = "step_cells" if "step_cells_max_registers" in caps else "contact_forces"
    assert getattr(capped.kernels, kernel).options["cuda_max_registers"] == next(iter(caps.values()))
    candidates = 0
    for _ in range(6):  # breaking starts near step 1000 and ends by 1500 (both realisations stopped)
        for solver in (plain, capped, no_contact):
            solver.simulate(250)
        candidates = max(candidates, int(plain.contact_count.numpy().sum()))
    assert plain.counters()["broken"].sum() > 50 and candidates > 0  # the contact kernel had work (5 on an H200)
    # and its forces mattered: the run without contact ends elsewhere
    assert any(not np.array_equal(a, b) for a, b in zip(_state(plain), _state(no_contact)))
    for a, b in zip(_state(plain), _state(capped)):
        np.testing.assert_array_equal(a, b)
