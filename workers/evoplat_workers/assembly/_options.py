"""Every parameter of an assembly simulation; **[code]** behaviour is the default everywhere.

[code]/[text] options (``SimOptions``; [code] is the default of each):
- ``positioning_error``: "squared" E_p = sum_k |L_k(1) - L_k(2)|^2 [code] (E_p(0) = 375) |
  "distance" plain distances [text].
- ``light_output``: "code" ln(l/l0) + 1 with 1/d^2 replaced by 1/0.2 when d^2 <= 0.2 |
  "text" ln(l/l0) with 1/d^2 saturated at 1/R^2 when d <= R = 0.2.
- ``tanh_sensors``: False, sensors fed raw to the CTRNN [code] | True, tanh of them [text].
- ``thruster_direction``: "start-position", the body-frame direction normalise(0, y, z - 0.25)
  of the robot's start position [code] | "body-axis", the body -x axis [text].
- ``adhesion_test``: "aabb" bounding-box overlap (getAABB), which fires before contact [code] |
  "contact" a contact point in the previous step [text].
- ``tether_sensor_holds``: True, the tension sensor keeps its last value while the tether is off
  [code] | False, it reads 0 [text-like alternative; the spec marks only the [code] behaviour].
- ``sensor_spheres``: True, robots see each other's sensor spheres (within centre distance 2.0)
  [code] | False, only the robot bodies.
- ``f_p_form``: "final" max(0, 375 - E_p(final)) [code] | "best" E_p(0) - min_t E_p(t) [text].
- ``f_l_form``: "code" sum_robots mean_t max(L + 2, 0) | "text" sum_robots mean_t L.
- ``f_x_form``: "code" sum_robots mean_t (1 - depth) | "text" sum_robots mean_t depth.
- ``f_f_form``: "code" sum_robots (2 - 2 used/10) | "text" sum_robots (1 - used/10).
Notes (no option): the proximity angles. The spec's theta formula lies in [-0.5, 0.5]; evoplat
adds 0.5 so that it lies in [0, 1] with the default 0.5: theta = asin(u_z) / pi + 0.5. The spec's
phi = (atan(y / x) + pi) / (2 pi) would lie in [0.25, 0.75] and read opposite directions alike;
evoplat uses atan2(y, x), so that phi covers [0, 1] (default 0.5) as "scaled to [0, 1]" says.
Not [code]/[text] but options too: ``steps`` (1040), ``dt`` (0.05), ``substeps`` (2), ``ccd``
(continuous collision detection for the robots, on).
"""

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
