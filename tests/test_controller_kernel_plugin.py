"""The "gcmpc-kernel" controller (fmu_build/controller/kernel.py): the Python DAS with its DAQP
solves on the C build of DAQP in one compiled call each, selectable by name like "gcmpc-c"."""

from __future__ import annotations

import pytest
from _bench_helpers import run_bench

from gcmpc_fmu import das
from gcmpc_fmu.controllers import available_controllers, controller_takes_vehicle, make_controller
from testbench.scenario import load_scenario


def test_it_is_a_registered_controller_that_takes_the_vehicle():
    assert "gcmpc-kernel" in available_controllers()
    assert controller_takes_vehicle("gcmpc-kernel")


def test_its_solves_go_through_the_kernel_and_keep_the_envelope(plant_fmus, tmp_path):
    """A 4 s slalom: every design registered its kernel plan once, the kernel answered the
    solves of the designs the run visited, the run completes inside the envelope,
    and the DAS settings given are kept beside the DAQP options it sets."""
    ctl = make_controller("gcmpc-kernel", solver_options={"daqp": {"iter_limit": 300}})
    assert ctl.name == "gcmpc-kernel"
    res = run_bench(load_scenario("slalom").with_overrides(duration=4.0), tmp_path / "k",
                    plant_fmus["fmi2"], controller=ctl)
    s = res.summary
    used = [m for m in ctl._mpcs.values() if m.backend_of("daqp").model is not None]
    print(s["controller"], s["status_counts"], len(used), "designs used")
    assert s["completed"] and s["controller"] == "gcmpc-kernel" and used
    kernels = [m.backend_of("daqp").kernel for m in used]
    assert all(k.registrations == 1 for k in kernels)  # each plan once (at prepare)
    assert sum(k.x_out is not None for k in kernels) >= 2  # designs the kernel solved
    opts = ctl.settings.solver_options["daqp"]
    assert opts["kernel"] is True and opts["iter_limit"] == 300 and opts["library"]
    for name in ("max_abs_r_over_r_max", "max_abs_alpha_r_over_peak"):
        assert s[name]["robust"] <= 1.0, name


def test_a_settings_object_is_refused():
    with pytest.raises(ValueError, match="not settings="):
        make_controller("gcmpc-kernel", settings=das.DasSettings())


@pytest.mark.parametrize("name", ["gcmpc", "gcmpc-c", "gcmpc-kernel",
                                  "fmu:build/fmus/slalom-horizon7/GCMPC_DAS-fmi2.fmu"])
def test_a_campaign_file_checks_its_settings_at_load(name):
    """[controller_config.<name>] of a controller built from the DAS settings (an "fmu:"
    controller's: those its FMU was built with): a misspelt key and a string for a bool are
    refused when the file loads, not as N failed runs."""
    from testbench.campaign.spec import CampaignError, check_controller

    with pytest.raises(CampaignError, match=r"\['horizn'\]: not settings of"):
        check_controller(name, {"horizn": 10}, "c.toml")
    with pytest.raises(CampaignError, match="soft must be true or false"):
        check_controller(name, {"soft": "false"}, "c.toml")
    check_controller(name, {"horizon": 10, "soft": False}, "c.toml")
