"""Named closed-loop scenarios: which arms carry which box along which motion, what the controller believes
about the payload, and which internal loading it is asked to hold.

Each scenario is registered like a problem set: a name, a one-line description, its options with their
defaults, and a builder. ``get_scenario("model-error-panda[loop=true]")`` (or ``get_scenario(name,
**options)``) returns a frozen ``Scenario``; the same string gives the same scenario on every machine, and
nothing in a scenario is random. ``Scenario.key`` is the canonical string (the options that differ from
the defaults, sorted), the identity a simulation's rows are resumed by.

The scenes and the motion are the suite's arm sets' (``problems.arms``): two Pandas holding a 3 kg box, or
two UR5s holding an 8 kg box, lifting it 0.2 m and turning it 30 degrees about the world y axis in 2 s
(quintic minimum-jerk), then holding still until ``horizon``.

Options of every scenario: ``rate`` (Hz, the control and integration rate), ``horizon`` (s, how long the
run lasts; the motion takes 2 s), ``loop`` (the internal-loading PI loop on or off) and ``definition``
(what the loop measures: ``"ns"``, the non-squeezing internal part of Erhart and Hirche, or ``"eps"``, the
paper's ``eps = M f`` with the proposed M at c1 = 1/2).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Mapping

import numpy as np

from ldbench.bench import ConfigError
from ldbench.problems import ProblemError
from ldbench.problems import arms as arm_scenes
from ldbench.problems.sets import coerce_value

DEFINITIONS = ("ns", "eps")
MOTION_DURATION = arm_scenes.DURATION

# Object-level PD gains: a critically damped error response with natural frequency 20 rad/s.
POSITION_GAIN = 400.0     # Kp, 1/s^2
VELOCITY_GAIN = 40.0      # Kd, 1/s
# The Panda's self-motion (null space of J_i): a PD law toward the scene's posture.
POSTURE_GAIN = 25.0       # 1/s^2
POSTURE_DAMPING = 10.0    # 1/s
# The internal-loading PI loop: e = P (f_desired - f_realised) (N, N·m), correction u = kp e + ki int(e dt).
LOOP_KP = 0.2             # -
LOOP_KI = 100.0           # 1/s

# The payload model error of the model-error and squeeze scenarios (what the controller believes).
MASS_ERROR = 1.2          # x the true mass
COM_ERROR = (0.02, 0.0, 0.0)  # m, in box axes: towards arm 2's grasp
INERTIA_ERROR = 1.3       # x the true inertia about the CoM


@dataclass(frozen=True)
class Payload:
    """A rigid box as a body: mass (kg), inertia about its CoM in box axes (kg m^2), CoM in box coordinates
    (m; the box frame is its geometric centre)."""

    mass: float
    inertia: np.ndarray
    com: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def describe(self) -> dict:
        return {"mass_kg": self.mass, "inertia_kgm2": np.asarray(self.inertia).tolist(),
                "com_m": np.asarray(self.com).tolist()}


@dataclass(frozen=True)
class SqueezeProfile:
    """The internal force reference along the grasp line: ``mean + amplitude sin(2 pi frequency t)`` (N,
    > 0 compresses the box, the sign of the metric ``squeeze``)."""

    mean: float
    amplitude: float
    frequency: float

    def __call__(self, t: float) -> float:
        return self.mean + self.amplitude * np.sin(2.0 * np.pi * self.frequency * t)

    def describe(self) -> dict:
        return {"mean_N": self.mean, "amplitude_N": self.amplitude, "frequency_Hz": self.frequency}


@dataclass(frozen=True)
class Scenario:
    """One closed-loop experiment (see the module docstring)."""

    name: str
    key: str
    description: str
    scene: arm_scenes.Scene
    motion: arm_scenes.BoxMotion
    payload: Payload
    model: Payload
    rate: float
    horizon: float
    loop: bool
    definition: str
    squeeze: SqueezeProfile | None
    options: Mapping[str, Any]
    gains: Mapping[str, float] = field(default_factory=lambda: {
        "position": POSITION_GAIN, "velocity": VELOCITY_GAIN, "posture": POSTURE_GAIN,
        "posture_damping": POSTURE_DAMPING, "loop_kp": LOOP_KP, "loop_ki": LOOP_KI})

    @property
    def robot(self) -> str:
        return self.scene.robot

    @property
    def dt(self) -> float:
        return 1.0 / self.rate

    @property
    def times(self) -> np.ndarray:
        """The control instants t_k = k / rate, from 0 to ``horizon`` inclusive."""
        return np.arange(int(np.floor(self.horizon * self.rate + 1e-9)) + 1) / self.rate

    @property
    def model_error(self) -> bool:
        p, m = self.payload, self.model
        return not (p.mass == m.mass and np.array_equal(p.inertia, m.inertia) and np.array_equal(p.com, m.com))

    def describe(self) -> dict:
        """JSON-compatible description for the run's provenance."""
        return {
            "name": self.name, "key": self.key, "description": self.description, "robot": self.robot,
            "options": dict(self.options), "payload": self.payload.describe(), "model": self.model.describe(),
            "rate_Hz": self.rate, "horizon_s": self.horizon, "steps": int(self.times.size),
            "loop": self.loop, "definition": self.definition,
            "squeeze": None if self.squeeze is None else self.squeeze.describe(),
            "gains": dict(self.gains),
            "motion": {"lift_m": self.motion.lift.tolist(), "turn_axis": self.motion.axis.tolist(),
                       "turn_rad": self.motion.angle, "duration_s": self.motion.duration,
                       "profile": "quintic minimum-jerk"},
        }


# ----------------------------------------------------------------------------------------------------
# The registry

@dataclass(frozen=True)
class ScenarioInfo:
    name: str
    description: str
    options: Mapping[str, Any]
    build: Callable[..., Scenario]


COMMON_OPTIONS = {"rate": 1000.0, "horizon": 2.5, "loop": False, "definition": "ns"}
_REGISTRY: dict[str, ScenarioInfo] = {}


def _register(name: str, description: str, options: Mapping[str, Any] | None = None):
    def wrap(build):
        _REGISTRY[name] = ScenarioInfo(name, description, {**COMMON_OPTIONS, **(options or {})}, build)
        return build
    return wrap


def true_payload(scene: arm_scenes.Scene) -> Payload:
    return Payload(scene.mass, scene.inertia_body, np.zeros(3))


def wrong_payload(true: Payload) -> Payload:
    """The model-error payload: mass x1.2, CoM 2 cm off along the box's x axis, inertia x1.3."""
    return Payload(MASS_ERROR * true.mass, INERTIA_ERROR * np.asarray(true.inertia), np.array(COM_ERROR))


def _scenario(name: str, options: Mapping[str, Any], description: str, robot: str, *, mass: float | None = None,
              model_error: bool = False, squeeze: SqueezeProfile | None = None) -> Scenario:
    rate, horizon = options["rate"], options["horizon"]
    if not (np.isfinite(rate) and rate > 0):
        raise ProblemError(f"scenario {name!r}: option rate={rate!r} breaks the rule rate > 0 (Hz)")
    if not (np.isfinite(horizon) and horizon >= 1.0 / rate):
        raise ProblemError(f"scenario {name!r}: option horizon={horizon!r} breaks the rule horizon >= 1/rate (s)")
    if options["definition"] not in DEFINITIONS:
        raise ProblemError(f"scenario {name!r}: option definition={options['definition']!r} is unknown; the rule "
                           f"is one of {', '.join(DEFINITIONS)}")
    scene = arm_scenes.SCENES[robot]()
    if mass is not None:
        if not (np.isfinite(mass) and mass > 0):
            raise ProblemError(f"scenario {name!r}: option mass={mass!r} breaks the rule mass > 0 (kg)")
        scene = replace(scene, mass=float(mass))
    payload = true_payload(scene)
    return Scenario(
        name=name, key=scenario_key(name, options), description=description, scene=scene,
        motion=arm_scenes.lift_turn(scene), payload=payload, model=wrong_payload(payload) if model_error else payload,
        rate=float(rate), horizon=float(horizon), loop=bool(options["loop"]), definition=str(options["definition"]),
        squeeze=squeeze, options=dict(options))


@_register("lift-turn-panda", "two Pandas lift and turn a 3 kg box; exact payload model")
def _lift_turn_panda(**o) -> Scenario:
    return _scenario("lift-turn-panda", o, _REGISTRY["lift-turn-panda"].description, "panda")


@_register("lift-turn-ur5", "two UR5s lift and turn an 8 kg box; exact payload model")
def _lift_turn_ur5(**o) -> Scenario:
    return _scenario("lift-turn-ur5", o, _REGISTRY["lift-turn-ur5"].description, "ur5")


@_register("model-error-panda", "lift-turn-panda, the controller's payload model off: mass +20 %, CoM 2 cm, inertia x1.3")
def _model_error_panda(**o) -> Scenario:
    return _scenario("model-error-panda", o, _REGISTRY["model-error-panda"].description, "panda", model_error=True)


@_register("model-error-ur5", "lift-turn-ur5, the controller's payload model off: mass +20 %, CoM 2 cm, inertia x1.3")
def _model_error_ur5(**o) -> Scenario:
    return _scenario("model-error-ur5", o, _REGISTRY["model-error-ur5"].description, "ur5", model_error=True)


@_register("heavy-panda", "two Pandas lift and turn a 12 kg box: the joint-torque limits bind", {"mass": 12.0})
def _heavy_panda(**o) -> Scenario:
    return _scenario("heavy-panda", o, _REGISTRY["heavy-panda"].description, "panda", mass=o["mass"])


@_register("squeeze-panda", "lift-turn-panda with the payload model error, holding a squeeze of 20 N with a 5 N, "
           "0.5 Hz ripple", {"loop": True, "mean": 20.0, "amplitude": 5.0, "frequency": 0.5})
def _squeeze_panda(**o) -> Scenario:
    profile = SqueezeProfile(float(o["mean"]), float(o["amplitude"]), float(o["frequency"]))
    if not (np.isfinite(profile.frequency) and profile.frequency >= 0):
        raise ProblemError(f"scenario 'squeeze-panda': option frequency={profile.frequency!r} breaks the rule "
                           f"frequency >= 0 (Hz)")
    return _scenario("squeeze-panda", o, _REGISTRY["squeeze-panda"].description, "panda", model_error=True,
                     squeeze=profile)


# The scenarios `ldbench simulate` runs by default: each named one, and the model-error and squeeze cases
# with and without the internal-loading loop, so that its effect can be read off side by side.
DEFAULT_SCENARIOS = (
    "lift-turn-panda", "lift-turn-ur5", "model-error-panda", "model-error-panda[loop=true]", "model-error-ur5",
    "model-error-ur5[loop=true]", "heavy-panda", "squeeze-panda", "squeeze-panda[loop=false]",
)


def available_scenarios() -> list[str]:
    return list(_REGISTRY)


def scenario_info(name: str) -> ScenarioInfo:
    if name not in _REGISTRY:
        raise ConfigError(f"scenario: {name!r} is unknown; the known scenarios are {', '.join(_REGISTRY)}")
    return _REGISTRY[name]


_SPEC = re.compile(r"^\s*([A-Za-z0-9_.\-]+)\s*(?:\[(.*)\])?\s*$")


def parse_scenario(text: str) -> tuple[str, dict[str, Any]]:
    """``"name"`` or ``"name[k=v,...]"`` into the scenario name and its resolved options (defaults filled in)."""
    m = _SPEC.match(text) if isinstance(text, str) else None
    if not m:
        raise ConfigError(f"scenario {text!r} is malformed; the rule is name or name[k=v,...]")
    name, inner = m.group(1), m.group(2)
    scenario_info(name)  # an unknown name is an error here
    given: dict[str, str] = {}
    if inner is not None:
        for part in inner.split(","):
            key, eq, value = part.partition("=")
            if not eq or not key.strip() or not value.strip():
                raise ConfigError(f"scenario {text!r}: option {part!r} is malformed; the rule is k=v")
            given[key.strip()] = value.strip()
    return name, resolve_options(name, given)


def resolve_options(name: str, options: Mapping[str, Any]) -> dict[str, Any]:
    info = scenario_info(name)
    unknown = sorted(set(options) - set(info.options))
    if unknown:
        accepted = ", ".join(f"{k}={v!r}" for k, v in info.options.items())
        raise ConfigError(f"scenario {name!r}: unknown option {unknown[0]!r}; accepted options: {accepted}")
    resolved = dict(info.options)
    for key, value in options.items():
        try:
            resolved[key] = coerce_value(value, info.options[key])
        except ValueError as exc:
            raise ConfigError(f"scenario {name!r}: option {key}={value!r} is rejected ({exc}; default "
                              f"{info.options[key]!r})") from None
    return resolved


def scenario_key(name: str, options: Mapping[str, Any]) -> str:
    """The canonical string of a scenario: ``name`` and the options that differ from the defaults, sorted."""
    defaults = scenario_info(name).options
    changed = sorted((k, v) for k, v in options.items() if v != defaults[k])
    if not changed:
        return name
    return f"{name}[{','.join(f'{k}={str(v).lower() if isinstance(v, bool) else v}' for k, v in changed)}]"


def get_scenario(spec: str, **options) -> Scenario:
    """The scenario of ``spec`` (``"name"`` or ``"name[k=v,...]"``), with ``options`` on top."""
    name, resolved = parse_scenario(spec)
    given = {k: v for k, v in resolved.items() if v != scenario_info(name).options[k]}
    clash = sorted(set(given) & set(options))
    if clash:
        raise ConfigError(f"scenario {spec!r}: option {clash[0]!r} is given both in the string and as a keyword")
    resolved = resolve_options(name, {**given, **options})
    try:
        return scenario_info(name).build(**resolved)
    except ProblemError as exc:
        raise ConfigError(str(exc)) from None
