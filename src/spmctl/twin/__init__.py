"""The digital twin of the device: steppers, the built mechanism, IMU, MCU clock and motion
capture; the firmware-side ``HardwareInterface`` plus the lab's ``LabView`` (docs/twin.md)."""

from spmctl.hardware import HardwareInterface, ImuSamples
from spmctl.twin.driver import OpenLoopRun, OpenLoopSchedule, open_loop_schedule, run_open_loop
from spmctl.twin.lab import LabView
from spmctl.twin.mechanism import TrueMechanism
from spmctl.twin.mocap import MocapFrames, write_vicon_csv
from spmctl.twin.settings import (
    PRESETS,
    ClockSettings,
    ImuSettings,
    MechanismSettings,
    MocapSettings,
    StepGeneratorSettings,
    StepperSettings,
    TwinSettings,
    load_settings,
    preset,
    settings_from_dict,
)
from spmctl.twin.stepper import StepEvent
from spmctl.twin.records import Recording, TruthRecord, UpdateRecord
from spmctl.twin.twin import DigitalTwin

__all__ = [
    "ClockSettings",
    "DigitalTwin",
    "HardwareInterface",
    "ImuSamples",
    "ImuSettings",
    "LabView",
    "MechanismSettings",
    "MocapFrames",
    "MocapSettings",
    "OpenLoopRun",
    "OpenLoopSchedule",
    "PRESETS",
    "Recording",
    "StepEvent",
    "StepGeneratorSettings",
    "StepperSettings",
    "TrueMechanism",
    "TruthRecord",
    "TwinSettings",
    "UpdateRecord",
    "load_settings",
    "open_loop_schedule",
    "preset",
    "run_open_loop",
    "settings_from_dict",
    "write_vicon_csv",
]
