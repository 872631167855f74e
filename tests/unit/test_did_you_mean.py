"""Unknown names get the closest known one suggested: faults, parameters, actions, profiles, keys."""

from __future__ import annotations

import pytest

from esp32emu import Emulator
from esp32emu.cli import _ctl_request
from esp32emu.errors import ControlError, FaultError, ProfileError, did_you_mean
from esp32emu.faults import validate_fault
from esp32emu.profile import load_profile, profile_from_dict


def test_close_and_far_names() -> None:
    assert did_you_mean("imu_nna", ["imu_nan", "imu_noise"]) == " (did you mean 'imu_nan'?)"
    assert did_you_mean("warp_drive", ["imu_nan", "rc_loss"]) == ""


def test_unknown_fault() -> None:
    with pytest.raises(FaultError, match=r"unknown fault 'imu_nna' \(did you mean 'imu_nan'\?\) \(known: "):
        validate_fault("imu_nna", {})
    with pytest.raises(ControlError, match="did you mean 'motor_dead'"):
        Emulator(seed=1).clear_fault("motor_ded")


def test_unknown_fault_parameter() -> None:
    with pytest.raises(FaultError, match=r"no parameter 'factr' \(did you mean 'factor'\?\)"):
        validate_fault("imu_noise", {"factr": "2"})


def test_unknown_ctl_action() -> None:
    with pytest.raises(ControlError, match=r"unknown action 'stnd' \(did you mean 'stand'\?\)"):
        _ctl_request("stnd", [])


def test_unknown_profile_and_keys() -> None:
    with pytest.raises(ProfileError, match="did you mean 'legacy-rc-only'"):
        load_profile("legacy-rc")
    with pytest.raises(
        ProfileError, match=r"unknown key jetson.heartbeat_timout_ms \(did you mean 'heartbeat_timeout_ms'"
    ):
        profile_from_dict({"jetson": {"heartbeat_timout_ms": 100}})
    with pytest.raises(ProfileError, match=r"unknown key 'jetsn' \(did you mean 'jetson'\?\)"):
        profile_from_dict({"jetsn": {}})
