"""Motion cueing: a vehicle recording turned into a trajectory the platform can make.

``cue(read_vehicle_csv(path), profile, mode)`` -> ``CueResult`` (trajectory, fidelity, device
check). docs/cueing.md explains the input forms, the two modes, the limits and the results.
"""

from spmctl.cueing.envelope import DeviceEnvelope, EnvelopeCheck
from spmctl.cueing.fidelity import Fidelity, felt_motion
from spmctl.cueing.manoeuvres import MANOEUVRES, Manoeuvre, manoeuvre
from spmctl.cueing.pipeline import MODES, CueResult, cue, write_trajectory_csv
from spmctl.cueing.profiles import PROFILES, CueingProfile, load_profile, profile
from spmctl.cueing.vehicle import VehicleMotion, read_vehicle_csv

__all__ = ["DeviceEnvelope", "EnvelopeCheck", "Fidelity", "felt_motion", "MANOEUVRES",
           "Manoeuvre", "manoeuvre", "MODES", "CueResult", "cue", "write_trajectory_csv",
           "PROFILES", "CueingProfile", "load_profile", "profile", "VehicleMotion",
           "read_vehicle_csv"]
