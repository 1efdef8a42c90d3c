"""Settings are checked where they are read, with one message shape for every class."""

from __future__ import annotations

import math
import re

import pytest

from spmctl.calibration import CalibrationSettings
from spmctl.config import check_choice, check_number
from spmctl.control import ActuatorLimits, PIDSettings
from spmctl.device.fifo import FifoSettings
from spmctl.errors import ConfigError
from spmctl.estimation import MekfSettings
from spmctl.host.session import SessionSettings

MESSAGE = re.compile(r"^\w+(\.\w+)*\.\w+ must be .+, got .+$")


@pytest.mark.parametrize("make", [
    lambda: CalibrationSettings(max_gap_s=-1.0),
    lambda: CalibrationSettings(loss="l3"),
    lambda: ActuatorLimits(microsteps=0),
    lambda: PIDSettings(kp=math.nan),
    lambda: FifoSettings(capacity_bytes=1.5),
    lambda: MekfSettings(gyro_noise=-1.0),
    lambda: SessionSettings(mode="sideways"),
    lambda: SessionSettings(home_timeout_s=0.0),
])
def test_every_settings_class_raises_one_uniform_config_error(make):
    with pytest.raises(ConfigError) as err:
        make()
    assert MESSAGE.match(str(err.value)), str(err.value)


def test_check_number_names_bounds_unit_and_value():
    assert check_number("S", "x", 2.0, unit="s", above=0) == 2.0
    with pytest.raises(ConfigError, match=r"^S\.x must be a finite number > 0 \(s\), got -1$"):
        check_number("S", "x", -1, unit="s", above=0)
    with pytest.raises(ConfigError, match="an integer >= 1"):
        check_number("S", "n", True, integer=True, minval=1)
    assert check_number("S", "lim", math.inf, minval=0, finite=False) == math.inf
    assert check_number("S", "opt", None, none_ok=True) is None
    with pytest.raises(ConfigError, match="one of a, b, got 'c'"):
        check_choice("S", "k", "c", ("a", "b"))
