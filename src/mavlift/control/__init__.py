"""Control laws of the paper (energy, energy-basic, PD, LQR), Remark 1 and Remark 2."""

from mavlift.control.gains import EnergyGains, LQRGains, LQRWeights, PDGains
from mavlift.control.laws import (
    LAW_NAMES,
    BasicEnergyLaw,
    EnergyLaw,
    KernelSpec,
    Law,
    LQRLaw,
    PDLaw,
    Target,
)
from mavlift.control.lqr import design_lqr
from mavlift.control.remarks import (
    ActuatorLimits,
    ForceCommand,
    Remark2Check,
    ThrustAttitude,
    remark1,
    remark2,
)

__all__ = [
    "LAW_NAMES",
    "ActuatorLimits",
    "BasicEnergyLaw",
    "EnergyGains",
    "EnergyLaw",
    "ForceCommand",
    "KernelSpec",
    "LQRGains",
    "LQRLaw",
    "LQRWeights",
    "Law",
    "PDGains",
    "PDLaw",
    "Remark2Check",
    "Target",
    "ThrustAttitude",
    "design_lqr",
    "remark1",
    "remark2",
]
