"""Every parameter of an assembly simulation; **[code]** behaviour is the default everywhere."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

_CHOICES: dict[str, tuple[str, ...]] = {
    "positioning_error": ("squared", "distance"),
    "thruster_direction": ("start-position", "body-axis"),
    "light_output": ("code", "text"),
    "adhesion_test": ("aabb", "contact"),
    "f_p_form": ("final", "best"),
    "f_l_form": ("code", "text"),
    "f_x_form": ("code", "text"),
    "f_f_form": ("code", "text"),
}


@dataclass(frozen=True)
class SimOptions:
    """Simulation options. Each [code]/[text] difference of specs/assembly.md is one field.

    Attributes:
        steps: control steps (1040 = 52 s).
        dt: control time step.
        substeps: physics steps per control step.
        ccd: continuous collision detection for the robots (stops fast robots tunnelling).
        sensor_spheres: robots detect each other's 1.0 sensor spheres, i.e. see each other within
            centre distance 2.0 ([code]); otherwise they see only the 0.25 robot sphere.
        tanh_sensors: feed tanh of the sensors to the CTRNN ([text]) instead of the raw values.
        positioning_error: "squared" sum of squared light distances ([code]) or "distance".
        thruster_direction: "start-position" ([code]) or "body-axis" ([text]).
        light_output: "code" ln(l/l0) + 1 with 1/d^2 saturated at d^2 <= 0.2, or "text" ln(l/l0)
            saturated at 1/R^2 for d <= R = 0.2.
        adhesion_test: "aabb" bounding-box overlap ([code]) or "contact" ([text]).
        tether_sensor_holds: the tension sensor keeps its last value while the tether is off
            ([code]); otherwise it reads 0.
        f_p_form: "final" max(0, 375 - E_p(final)) ([code]) or "best" E_p(0) - min_t E_p(t)
            ([text]).
        f_l_form: "code" sum of mean max(L + 2, 0) or "text" sum of mean L.
        f_x_form: "code" sum of mean (1 - depth) or "text" sum of mean depth.
        f_f_form: "code" sum of (2 - 2 used/10) or "text" sum of (1 - used/10).
    """

    steps: int = 1040
    dt: float = 0.05
    substeps: int = 2
    ccd: bool = True
    sensor_spheres: bool = True
    tanh_sensors: bool = False
    positioning_error: str = "squared"
    thruster_direction: str = "start-position"
    light_output: str = "code"
    adhesion_test: str = "aabb"
    tether_sensor_holds: bool = True
    f_p_form: str = "final"
    f_l_form: str = "code"
    f_x_form: str = "code"
    f_f_form: str = "code"

    def __post_init__(self) -> None:
        for name, allowed in _CHOICES.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, not {getattr(self, name)!r}")
        if self.steps < 1 or self.substeps < 1 or not self.dt > 0:
            raise ValueError("steps and substeps must be >= 1 and dt > 0")

    @classmethod
    def from_mapping(cls, values: dict[str, Any]) -> SimOptions:
        """Options from a parameter mapping, ignoring keys that are not options."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in values.items() if k in names})
