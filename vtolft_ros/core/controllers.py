# SPDX-License-Identifier: Apache-2.0
"""Controller factory: the same constructors serve the in-process loop and the ROS 2 nodes.

- ``proposed``: force command (11) + dynamics estimator (12)-(14); torque (24) + estimator (25)-(27).
- ``nonsingular``: the same laws without estimator (the paper's Case I baseline).
- ``observer``: the same laws with the nonlinear disturbance observer (gains L_p, L_a) in place of
  the dynamics estimator (the paper's Section 5 baseline).
- ``pid``: the PX4-style cascade (vtolft_ros.core.pid).
"""

from __future__ import annotations

from ..errors import ConfigError
from .attitude_control import ProposedAttitudeController
from .estimator import DynamicsEstimator3
from .observer import DisturbanceObserver3
from .params import CONTROLLERS, Params
from .pid import PidAttitudeController, PidPositionController
from .position_control import ProposedPositionController


def _check(name: str):
    if name not in CONTROLLERS:
        raise ConfigError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}")


def estimator_spec(name: str, params: Params, loop: str):
    """The estimator of ``loop`` ("position" or "attitude") for controller ``name``: ("obs", L 1/s) for the
    observer baseline, ("est", alpha s) for the dynamics estimator, None for none (nonsingular, pid, or the
    loop's ``estimator`` switched off). The batched loop (core/batch.py) builds its own from the same choice."""
    if name in ("nonsingular", "pid") or not getattr(params, loop).estimator:
        return None
    if name == "observer":
        return "obs", params.observer.l_p if loop == "position" else params.observer.l_a
    return "est", params.position.alpha_p if loop == "position" else params.attitude.alpha_a


def _estimator(name: str, params: Params, loop: str, dt: float):
    spec = estimator_spec(name, params, loop)
    return None if spec is None else (DisturbanceObserver3 if spec[0] == "obs" else DynamicsEstimator3)(spec[1], dt)


def make_position_controller(name: str, params: Params):
    _check(name)
    dt = 1.0 / params.position.rate_hz
    if name == "pid":
        return PidPositionController(params.vehicle, params.pid, dt)
    return ProposedPositionController(params.vehicle, params.position, _estimator(name, params, "position", dt))


def make_attitude_controller(name: str, params: Params):
    _check(name)
    dt = 1.0 / params.attitude.rate_hz
    if name == "pid":
        return PidAttitudeController(params.vehicle, params.pid, dt)
    return ProposedAttitudeController(params.vehicle, params.attitude, _estimator(name, params, "attitude", dt))
