"""The non-adaptive (Corradini et al. 2003) law of the neuroadaptive controller, pure Python (the
standard library alone, and the pinned `tomli` backport before Python 3.11): the tracking error
of eq (2), the law of eqs (33)-(36) with the robot's true nominal functions (src/paper/control.rs,
`NominalController`), and the scenario's parameters.

    from nominal_law import NominalLaw, load_scenario, tracking_error

    period, poles, divergence_limit = load_scenario(Path("configs/nominal.toml"), standby=False)
    law = NominalLaw(poles, period)
    v, w = law.command(tracking_error(x, y, theta, x_r, y_r, theta_r), v_r, w_r)

Every floating-point operation is done in the order of the Rust code, so its commands are bit for
bit those of the Rust controller (IEEE doubles, no fused multiply-add, the same libm). The
programs that use it: nominal_controller.py (the controller slot, over iceoryx2) and
examples/ros2/nominal_controller_node.py (the same law as an rclpy node).
"""

import math
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11: the pinned backport (requirements.txt)
    import tomli as tomllib

PI = math.pi
TAU = 2.0 * math.pi
# Smallest |v_r| the e2 gain divides by (MIN_REFERENCE_SPEED in src/paper/control.rs).
MIN_REFERENCE_SPEED = 1e-6


class BadInput(Exception):
    """A scenario that cannot be read, or lacks a field; the message names the file and field."""


# ---- the law, in the operation order of src/paper/robot.rs and src/paper/control.rs ----

def round_half_away(x: float) -> float:
    """Rust's f64::round (halves away from zero; Python's round() rounds halves to even)."""
    r = float(math.trunc(x))
    if abs(x - r) >= 0.5:
        r += math.copysign(1.0, x)
    return r


def wrap_angle(angle: float) -> float:
    """To (−π, π]."""
    wrapped = angle - TAU * round_half_away(angle / TAU)
    return wrapped + TAU if wrapped <= -PI else wrapped


def tracking_error(x, y, theta, x_r, y_r, theta_r):
    """Eq (2): e = Rot(θ)(q_r − q), e3 wrapped."""
    dx, dy = x_r - x, y_r - y
    sin, cos = math.sin(theta), math.cos(theta)
    return (cos * dx + sin * dy, -sin * dx + cos * dy, wrap_angle(theta_r - theta))


class NominalLaw:
    """Eqs (33)-(36) with the true error model f, G of eqs (5)-(6) and the nominal T."""

    def __init__(self, poles, period: float):
        l1, l2, l3 = poles
        self.k1 = 1.0 - l1
        self.k3 = 2.0 - l2 - l3
        self.k2_times_t_vr = (1.0 - l2) * (1.0 - l3)
        self.period = period

    def k2(self, v_r: float) -> float:
        speed = math.copysign(MIN_REFERENCE_SPEED, v_r) if abs(v_r) < MIN_REFERENCE_SPEED else v_r
        return self.k2_times_t_vr / (self.period * speed)

    def command(self, e, v_r: float, w_r: float):
        e1, e2, e3 = e
        t = self.period
        # f (eq 5) and G (eq 6); the law's terms (34): h1 = g12, h3 = f3 − e3, h4 = f1 − e1,
        # T_v = −g11 = T, T_w = −g32 = T.
        f1 = e1 + t * v_r * math.cos(e3)
        f3 = e3 + t * w_r
        h1 = t * e2
        h3 = f3 - e3
        h4 = f1 - e1
        t_v = -(-t)
        t_w = -(-t)
        # Eq (35).
        w = (h3 + self.k2(v_r) * e2 + self.k3 * e3) / t_w
        v = (self.k1 * e1 + h1 * w + h4) / t_v
        return v, w


# ---- the scenario ----

def read_scenario(path: Path) -> dict:
    """The scenario file as a dict; an unreadable or malformed file is a BadInput naming it."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise BadInput(f"{path}: {e}") from None


def scenario_field(scenario: dict, path: Path, dotted: str):
    """The value at `dotted` (e.g. "timing.period_s"); a missing one is a BadInput naming it."""
    value = scenario
    for key in dotted.split("."):
        if not isinstance(value, dict) or key not in value:
            raise BadInput(f"{path}: field `{dotted}` is missing")
        value = value[key]
    return value


def load_scenario(path: Path, standby: bool):
    """(period, poles, divergence limit) from the scenario; errors name the file and field."""
    scenario = read_scenario(path)

    def field(dotted: str):
        return scenario_field(scenario, path, dotted)

    kind = field("controller.kind")
    if kind != "nominal" and not standby:
        raise BadInput(
            f"{path}: field `controller.kind` = {kind!r}: this controller implements the "
            "nominal law only")
    period = float(field("timing.period_s"))
    poles = [float(p) for p in field("controller.poles")]
    limit = float(field("evaluation.divergence_limit_m"))
    if not (period > 0 and len(poles) == 3 and all(abs(p) < 1 for p in poles)):
        raise BadInput(f"{path}: fields `timing.period_s` / `controller.poles` are not valid")
    return period, poles, limit
